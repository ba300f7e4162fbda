"""Studies built of many simulations: implicit against explicit, mesh refinement, parameter sweeps on
an existing engine (processes, Dask), the validation against the publication and its report.

Imports only simulation and the layers below it; the command line (cli.py) sits on top."""
