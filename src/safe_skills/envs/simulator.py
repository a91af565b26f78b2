"""The simulator of the AMBIDEX scene: Newton's SolverMuJoCo on the scene's model, and the robot's contact sensing."""

from __future__ import annotations

from typing import Any

import numpy as np

import newton
from newton.solvers import SolverMuJoCo
from safe_skills.envs.ambidex_box_cfg import SimCfg
from safe_skills.envs.scene import SceneLayout


def make_solver(model: newton.Model, sim: SimCfg) -> SolverMuJoCo:
    """SolverMuJoCo on the mujoco-warp backend, one MuJoCo world per env world, as ``sim`` configures it."""
    solver = SolverMuJoCo(
        model,
        use_mujoco_cpu=False,
        separate_worlds=True,
        njmax=sim.njmax,
        nconmax=sim.nconmax,
        iterations=sim.iterations,
        ls_iterations=sim.ls_iterations,
        solver=sim.solver,
        integrator=sim.integrator,
        cone=sim.cone,
    )
    import mujoco_warp as mjw

    # Warn (printf from kernels) only about real overflows, not about hitting the iteration limit.
    quiet = mjw.OverflowType.ITERATIONS | mjw.OverflowType.LS_ITERATIONS
    solver.mjw_model.opt.warn_overflow = int(mjw.OverflowType.ALL & ~quiet)
    return solver


def contact_sensing(model: newton.Model, solver: SolverMuJoCo, layout: SceneLayout) -> tuple[Any, Any, Any, Any]:
    """(collision pipeline, contacts, contact sensor, solver observables) that measure the net contact force
    on every robot body; the sensor's rows are world-major by body index (checked)."""
    pipeline = newton.CollisionPipeline(model, rigid_contact_max=solver.get_max_contact_count(), soft_contact_max=0)
    contacts = pipeline.contacts()
    robot_bodies = [w * layout.bodies_per_world + b for w in range(layout.num_worlds) for b in layout.robot_bodies]
    sensor = newton.sensors.SensorContact(
        model, sensing_bodies=robot_bodies, measure_total=True, request_contact_attributes=False
    )
    kinds = set(sensor.solver_observable_kinds) | {SolverMuJoCo.ObservableKind.OVERFLOW}
    observables = solver.observables(kinds, contacts=contacts)
    sensed = np.asarray(sensor.sensing_indices if hasattr(sensor, "sensing_indices") else [])
    if sensed.size and not np.array_equal(sensed.ravel(), np.array(robot_bodies)):
        raise RuntimeError("contact sensor rows are not ordered world-major by body index")
    return pipeline, contacts, sensor, observables
