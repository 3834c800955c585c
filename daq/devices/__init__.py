"""Device drivers: each owns a transport and a codec; never imports daq.sim."""
