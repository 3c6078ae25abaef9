"""The controller core: the plain-float math that the head and every module run (no numpy).

Parameters and presets, the admittance step, the CPG oscillators, where the joints
and the travelling windows' edges sit, and a module's own setpoint from the head's
broadcast. The head process (head_planner) and the module process (modules.core)
both import it; it imports neither.
"""
