"""The generated C of the MPC's QP (bench/mpc_codegen.py), compiled with gcc: the same answers."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from bench.mpc_codegen import CompiledQp, build, generate
from bench.mpc_plant import PlantVariation, WallPlant
from companion.config import load_config
from mpc.controller import MpcMode, MpcReference, MpcStatus, ThrusterMpc
from mpc.model import ThrusterModel
from mpc.qp import ThrusterQp
from mpc.settings import MpcSettings

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def test_compiled_qp_matches_the_interpreted_one(tmp_path):
    config = load_config()
    untimed = replace(config.mpc, deadline_s=3600.0)  # never a timing fallback
    interpreted = ThrusterMpc.from_config(config, untimed)
    library = build(generate(interpreted.qp, tmp_path))
    compiled = ThrusterMpc(
        interpreted.model, interpreted.settings, CompiledQp(interpreted.qp, library)
    )
    plant = WallPlant(interpreted.model, PlantVariation(wall_attraction_n=0.3), 2.5, 0.0, -0.2)
    for k in range(150):  # 3 s of the approach, with a sideways request from 1 s
        state = plant.state()
        reference = MpcReference(MpcMode.HOLD, 1.0, along_speed_mps=0.2 if k > 50 else 0.0)
        a, b = interpreted.step(state, reference), compiled.step(state, reference)
        assert a.status is b.status is MpcStatus.SOLVED
        # Same arithmetic up to compiler reordering of floating-point sums.
        assert np.allclose(a.forces_n, b.forces_n, atol=1e-9)
        assert np.allclose(a.predicted_states, b.predicted_states, atol=1e-9)
        plant.advance(a.forces_n, interpreted.settings.tick_s)


def test_codegen_needs_daqp(tmp_path):
    model = ThrusterModel.from_vehicle(load_config().vehicle)
    with pytest.raises(ValueError, match="daqp"):
        generate(ThrusterQp(model, MpcSettings(solver="osqp")), tmp_path)
