"""hybrid_drake: hybrid position/force control in Drake (Fisher & Mujtaba 1991)."""

__version__ = "0.2.0"
