"""A module process needs no numpy: its whole control path runs in a process that never imports it.

The subprocess decodes real head broadcasts from the wire, runs `modules.core.update`
fresh and dead-reckoned (far enough for windows to be born and retired), and a CPG
module; the setpoints must equal the in-process controller's, bit for bit. Of
head_planner a module imports only the controller core (head_planner.core), and
never the head process, the world, deployment or PyBullet.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from head_planner import wire
from head_planner.controller import controller_params
from head_planner.head import head_step
from head_planner.core.module_side import joint_setpoint
from head_planner.shape_state import initial_shape_state
from systemrun import ROOT
from transport.messages import encode

MODULE_SIDE = r"""
import json, sys
from modules import core
from transport.messages import ShapeState
from transport.messages import decode
cases = json.loads(sys.stdin.read())
out = []
for case in cases:
    msg = decode(bytes.fromhex(case["payload"]), ShapeState)
    spec = core.make_spec(case["index"], 18, case["controller"], initial_phase=0.5)
    state = core.State()
    row = []
    for later in case["later"]:
        inputs = core.Inputs(t=msg.t + later, shape_t=msg.t + later, motor=0.01, output=0.02, shape=msg,
                             shape_age=0.0, encoder_age=0.0)
        state, outputs = core.update(spec, state, inputs)
        row.append(outputs.setpoint)
    out.append(row)
cpg = core.make_spec(4, 18, "cpg-decentral")
state, outputs = core.update(cpg, core.State(), core.Inputs(t=0.0, shape_t=0.0, motor=0.0, output=0.1, shape=None,
                             shape_age=float("inf"), encoder_age=0.0))
out.append([outputs.setpoint])
heavy = sorted({m.split(".")[0] for m in sys.modules} & {"numpy", "pybullet", "matplotlib", "sim_world", "deploy"})
heavy += sorted(m for m in sys.modules if m.startswith("head_planner.") and not m.startswith("head_planner.core"))
print(json.dumps({"setpoints": out, "heavy": heavy}))
"""
LATER = [0.0, 0.003, 0.05, 0.4, 1.3, 4.0]


def _broadcast(name, seed):
    from head_planner.body import active_joint_arc_lengths
    joint_s = active_joint_arc_lengths(18)
    params = controller_params(name, initial_phase=0.5)
    state = initial_shape_state(params, joint_s, 0.0)
    rng = np.random.default_rng(seed)
    for k in range(1, 301):
        state = head_step(state, params, joint_s, rng.normal(0, 2.0, len(joint_s)), k * 0.005, 0.005)
    return params, state


@pytest.mark.parametrize("index", [0, 8, 16])
def test_the_module_control_path_runs_without_numpy_and_matches_the_head(index):
    names = ["amp-wave-phase", "central", "decentral", "gaussian-amp", "serpenoid"]
    cases, expected = [], []
    for seed, name in enumerate(names):
        params, state = _broadcast(name, seed)
        msg = wire.shape_message(state, "sea", "head", 1, 7, 0.0)
        cases.append({"payload": encode(msg).hex(), "index": index, "controller": name, "later": LATER})
        s = (index + 0.5) / 18
        expected.append([joint_setpoint(state, params, s, state.t + later) for later in LATER])
    out = subprocess.run([sys.executable, "-c", MODULE_SIDE], input=json.dumps(cases), cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["heavy"] == []
    assert result["setpoints"][:-1] == expected
    assert abs(result["setpoints"][-1][0]) <= np.pi / 2  # the CPG module ran too


def test_the_module_process_imports_only_the_controller_core_of_head_planner():
    code = ("import sys, modules.process\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', 'pybullet', 'matplotlib', "
            "'sim_world', 'deploy', 'snake_cli') or m.startswith('head_planner.') "
            "and not m.startswith('head_planner.core')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
