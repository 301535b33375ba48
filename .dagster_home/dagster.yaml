# Local Dagster instance for `dagster dev` (DAGSTER_HOME defaults to this folder: see README).
concurrency:
  runs:
    max_concurrent_runs: 2   # a mission run is CPU-bound: about one per core
  pools:
    default_limit: 1         # the `catalog` pool: one writer of fleet.duckdb at a time
telemetry:
  enabled: false
run_monitoring:
  enabled: true              # fails a mission run past its dagster/max_runtime tag (MOBILITY_MISSION_TIMEOUT_S)
nux:
  enabled: false             # no "join the community" dialog on the first visit of the UI
