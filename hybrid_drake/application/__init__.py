"""What the commands do, apart from reading their arguments and printing:
the values checked (``inputs``), the world and the sensor built
(``world``), the gains resolved (``gains``), the schemes run and the runs'
tables (``simulate``, ``tables``), the root locus planned (``locus``), the
stability analyses' corners and summaries (``stability``), a map's grid
(``maps``), a tuning's world and file (``tune``), a sweep's checks and
cluster (``sweep``) and numbers and files a person reads (``formatting``).
``hybrid_drake.cli`` parses and prints around them; the examples and the
benchmarks share them.  Functions take plain values, not the parsed
arguments; bad input raises ``InputError`` (one line)."""
