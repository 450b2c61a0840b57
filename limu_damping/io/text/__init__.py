"""Text files in and out: numeric tables with one-line errors (:mod:`.table`), the series they
hold in the package's frames (:mod:`.series`), the generic CSV layout (:mod:`.csv_format`) and the
KF-GINS layout (:mod:`.kfgins`). docs/importing.md describes the layouts."""
