"""Studies: what is built from many analysed or simulated runs, a layer
above ``analysis`` (the import graph points one way: blocks → engines and
diagrams → tasks → analysis → studies → the application → cli;
``tests/test_imports.py``). ``tuning`` designs gains and certifies them by
the discrete analysis (``tune``, a box of worlds), ``sweeps`` runs a grid of
runs with resume, ``run_description`` is one run as a value with its key,
and ``maps`` draws stability over a grid of configurations or gains."""
