"""Dead-time compensation: the sent commands' segments and the predicted state."""

from __future__ import annotations

import numpy as np
import pytest

from adt.controller.delay import CommandBuffer, predict_with_model
from adt.controller.models import KinematicPrediction, KinematicSlipPrediction
from adt.evaluation.plant import KinematicPlant
from adt.vehicle.params import KinematicParams


def test_segments_cover_the_dead_time_with_the_commands_in_force() -> None:
    buf = CommandBuffer(0.0, np.array([4.0, 0.0]))
    buf.push(0.0, np.array([4.1, 0.01]))
    buf.push(0.3, np.array([4.2, 0.02]))
    seg = buf.segments(0.6, 0.5)
    # over [0.6, 1.1]: the command of 0.0 until 0.8, then the one of 0.3 (the one of 0.6 acts
    # from 1.1 on, it is the MPC's first input)
    assert [round(d, 9) for d, _, _ in seg] == [0.2, 0.3]
    assert [v for _, v, _ in seg] == [4.1, 4.2]
    assert sum(d for d, _, _ in seg) == pytest.approx(0.5)
    assert buf.segments(0.6, 0.0) == []


def test_prediction_matches_the_plant_with_the_same_model() -> None:
    p = KinematicParams()
    plant = KinematicPlant(p, dt=0.01)
    plant.reset(0.0, 0.0, 0.3, 0.1, 4.0)
    buf = CommandBuffer(0.0, np.array([4.0, 0.0]))
    t = 0.0
    cmds = [np.array([4.5, 0.1]), np.array([5.0, -0.15]), np.array([4.2, 0.05])]
    for u in cmds:
        buf.push(t, u)
        for _ in range(30):
            plant.step(float(u[0]), float(u[1]))
        t += 0.3
    x_now = plant.kinematic_state()
    pred, n_out = predict_with_model(p, KinematicPrediction(), x_now, buf.segments(t, 0.5),
                                     substep=0.25)
    for _ in range(50):
        plant.step(0.0, 0.0)  # the commands sent now do not act before t + 0.5
    np.testing.assert_allclose(pred, plant.kinematic_state(), atol=2e-3)
    assert n_out == 0


def test_slip_held_in_the_prediction_moves_the_front_axle_sideways() -> None:
    p = KinematicParams()
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 5.0])
    seg = [(0.5, 5.0, 0.0)]
    model = KinematicSlipPrediction("velocity")
    model.measure(x, -0.1)
    pred, _ = predict_with_model(p, model, x, seg)
    assert pred[1] == pytest.approx(5.0 * 0.5 * np.sin(-0.1), rel=1e-6)
