"""Byte pipes opened by URL: serial ports, sockets, ptys, loopback and replayed wire logs."""
