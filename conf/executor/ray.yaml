# Shard tasks on a Ray cluster: `address: auto` (or ray://HOST:10001) joins an existing one
# (as `ray job submit` sets up); null starts a local instance with `workers` CPUs.
kind: ray
workers: 2
address: null
retries: 2
