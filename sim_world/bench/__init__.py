"""The benches of the simulated trial: `snake bench fig6`, `spacing` and `tune`."""
