"""Hardware interface: message types, transports, process entry points."""
