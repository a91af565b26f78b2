"""Action spaces of the AMBIDEX scene: joint impedance (default) and raw torque.

The impedance law's gains come from each joint's effective inertia at the home pose, read off MuJoCo's
joint-space mass matrix (armature included): Kp_j = I_j w^2 and Kd_j = 2 zeta I_j w, w = 2 pi f, so every
joint, heavy shoulder or light wrist, answers a target step like a critically damped oscillator of
``stiffness_hz`` (before its torque saturates).
"""

from __future__ import annotations

import math

import numpy as np

from safe_skills.envs.ambidex_box_cfg import ActionCfg


def joint_inertias(mj_model, joint_names: tuple[str, ...], q_home: np.ndarray) -> np.ndarray:
    """Diagonal of MuJoCo's mass matrix (kg m^2, armature included) at ``q_home`` for the named joints.

    ``mj_model`` is one world of the scene (Newton's ``SolverMuJoCo.mj_model``); its joints are named
    ``<prefix>/<name>`` or ``<prefix>_<name>``.
    """
    import mujoco

    data = mujoco.MjData(mj_model)
    names = [mj_model.joint(i).name for i in range(mj_model.njnt)]
    ids = []
    for joint in joint_names:
        matches = [i for i, name in enumerate(names) if name == joint or name.endswith(("/" + joint, "_" + joint))]
        if len(matches) != 1:
            raise RuntimeError(f"joint {joint!r} found {len(matches)} times in the MuJoCo model ({names})")
        ids.append(matches[0])
    for i, q in zip(ids, q_home):
        data.qpos[mj_model.jnt_qposadr[i]] = q
    mujoco.mj_forward(mj_model, data)
    full = np.zeros((mj_model.nv, mj_model.nv))
    mujoco.mj_fullM(mj_model, data, full)  # mujoco >= 3.17 signature
    return np.array([full[mj_model.jnt_dofadr[i], mj_model.jnt_dofadr[i]] for i in ids])


def impedance_gains(cfg: ActionCfg, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Kp, Kd) per joint: from the inertias and ``stiffness_hz``/``damping_ratio``, or ``cfg.stiffness``."""
    omega = 2.0 * math.pi * cfg.stiffness_hz
    if cfg.stiffness is not None:
        kp = np.asarray(cfg.stiffness, dtype=np.float64)
        kd = 2.0 * cfg.damping_ratio * np.sqrt(kp * inertia)
    else:
        kp = inertia * omega**2
        kd = 2.0 * cfg.damping_ratio * inertia * omega
    return kp, kd
