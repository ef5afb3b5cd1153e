"""Bridges other than the plant: `replay` (a recorded run's plant/state as the clock master,
so the controllers rerun on recorded data) and `netem` (a relay adding delay, jitter and
loss to any bridge's streams). Neither imports the simulator (pyproject's layering contract).
"""
