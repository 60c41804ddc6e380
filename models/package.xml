<?xml version="1.0"?>
<package format="2">
  <name>hybrid_drake</name>
  <version>0.1.0</version>
  <description>Robot and environment models of hybrid_drake.</description>
  <maintainer email="hybrid-drake@example.invalid">hybrid_drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
