"""One SEA module: its control update (core), fault policy, hardware and process (no numpy, no PyBullet)."""
