"""Stage jobs: configuration, manifest, lock, executors and the runner."""
