"""Run records: the plain-file record of a run (config, meta, CSVs) and its lock."""
