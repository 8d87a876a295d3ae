"""The MCAP format of aliv: the crash-safe writer, the tolerant reader, and the layout of
converted flights."""
