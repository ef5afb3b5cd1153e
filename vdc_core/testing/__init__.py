"""Test support for the control law: a pinocchio plant and numpy forms of the compiled ticks.

Not part of the product: the tests, the demo and the benchmarks use it. It imports only
vdc_core (never plant_sim, services or benchmarks).
"""
