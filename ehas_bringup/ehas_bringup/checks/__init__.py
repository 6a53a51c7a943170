"""Measurements of the running graph: speed benches, start-stop stress, soak, inspection and faults."""
