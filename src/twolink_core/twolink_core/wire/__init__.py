"""Bytes and streams: the CDR codec (minimal encoding written, both read), what the
recorder records, and the order gates of the loop's stamped streams. May import only
the base modules."""
