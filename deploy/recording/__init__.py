"""A run's data: recorded to MCAP, replayed, watched live (`snake status`) and plotted."""
