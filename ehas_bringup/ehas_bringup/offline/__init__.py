"""The offline simulator: the graph's tick sequence on the same core objects, interpreted or compiled."""
