"""Applications built on the core: the demo, live driving, the raters' study and actuator tuning."""
