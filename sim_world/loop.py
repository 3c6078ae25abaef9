"""The per-tick loop of a trial, under the module name deploy/ and tuning/ import it by:
`run_loop`, `in_process_source` and `CommandSource` live in sim_world.trial."""
from __future__ import annotations

from sim_world.trial import CommandSource, in_process_source, run_loop

__all__ = ["CommandSource", "in_process_source", "run_loop"]
