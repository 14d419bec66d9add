"""Studies: many trials over gain modes, operators, sweeps and seeds, stored, analysed and plotted.

``design`` (the conditions, sweeps and trial ids), ``store`` (the SQLite results store), ``runner``
(local worker processes or a Dask cluster), ``export`` (CSV, Parquet); ``stats``, ``plots`` and
``report`` turn a store's records into tables and figures.
"""
