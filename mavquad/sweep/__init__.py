"""Parameter sweeps and Monte Carlo studies of the paper's mission, flown on Dask (docs/sweeps.md).

``keys`` names what can vary (dotted paths into the parameter files and run settings), ``spec``
turns ``--vary``/``--sample`` into rows of values, ``run`` flies them as chunks on a Dask cluster
streaming to a journal, ``report`` writes the tables, summary and figures; ``cli`` is
``mavquad sweep``.
"""
