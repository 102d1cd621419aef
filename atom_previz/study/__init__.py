"""Speed against accuracy: sweeps over integrators and dt, a fine reference, metrics,
stability limits and maps, charts, and the executors that spread runs (local
processes or Dask). See docs/study/results.md and the README's
"Speed against accuracy" section."""
