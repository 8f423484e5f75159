"""Bundled simulator worlds (TOML), read with :func:`respgrid.sim.load_world`."""
