"""The SbW vehicle plant: true physics, sensors, fault injection and scenarios."""
