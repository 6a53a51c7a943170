"""Recording: the MCAP writer and recorder node, the reader, repair and replay."""
