"""Drivers: devices behind the bus, each with a simulated backend and fault hooks."""
