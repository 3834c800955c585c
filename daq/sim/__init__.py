"""Device models with an injected clock, served over pty or TCP; never imports daq.devices."""
