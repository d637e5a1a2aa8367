"""What every published number comes from: the metrics, the MIB and KEYS benchmarks, the prediction
protocols, the speed benchmark and the provenance line each table states (docs/benchmark.md)."""
