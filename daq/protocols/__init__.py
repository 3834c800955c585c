"""Sans-IO codecs: bytes in, typed packets out. Nothing here does I/O or imports other daq layers."""
