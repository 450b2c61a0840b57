"""Monte-Carlo campaigns: scenarios x seeds x parameter grids, each run simulate -> process -> evaluate.

``limu-damping campaign SPEC.yaml --out DIR`` (docs/campaigns.md). One module per concept:

* :mod:`.spec`     -- the SPEC file, validated against the ParamSpec tables into a :class:`~.spec.Plan`
* :mod:`.run`      -- one run on a worker (bags in a temporary folder); never raises
* :mod:`.ledger`   -- the append-only record of finished runs (what resume reads)
* :mod:`.table`    -- the results table (``results.parquet`` + ``results.csv``), written atomically
* :mod:`.executor` -- the Dask cluster (or this process), progress, interruption
* :mod:`.summary`  -- the summary page (Markdown + HTML) with box plots per mode and cell
"""
