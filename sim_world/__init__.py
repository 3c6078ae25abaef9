"""The PyBullet world that stands in for the SEA snake.

Importing the package imports nothing heavy: `sim_world.sea`, `sim_world.pegs`,
`sim_world.metrics` and `sim_world.params` are numpy-only, so module processes may
use them; `sim_world.world` and `sim_world.trial` import PyBullet.
"""
