"""Device interfaces, the plugin registry, real drivers and the simulated station. Never imports Qt."""
