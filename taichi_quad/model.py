"""Static robot model derived from a :class:`ModelConfig`, plus NumPy kinematics.

The NumPy functions here are a second, independent implementation of the robot's
kinematics (the Taichi kernels have their own).  Tests use them to check energy and
momentum; rendering and analysis use them to draw the robot.

All batched arrays are shaped ``(n_envs, ...)``; ``q`` and ``qd`` are ``(n_envs, 11)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import numpy as np

from .config import N_LEGS, N_Q, ModelConfig

# link indices used by contact-point tables
SEG_UPPER = 0
SEG_LOWER = 1


@dataclass(frozen=True)
class Model:
    """Quantities that never change during a simulation (warp.sim's Model)."""

    config: ModelConfig
    hips: np.ndarray  # (4, 2) hip points in the body frame, m
    body_inertia: float  # kg m^2 about the body's centre of mass
    upper_inertia: float  # kg m^2 about the link's centre
    lower_inertia: float  # kg m^2 about the link's centre
    leg_points: np.ndarray  # (n_leg_points, 2): (segment, distance from the segment's top, m)
    body_points: np.ndarray  # (n_body_points, 2) body-frame contact points, m
    lower_point_mask: np.ndarray  # (n_leg_points,) bool: point lies on the lower leg

    @classmethod
    def from_config(cls, cfg: ModelConfig) -> "Model":
        hips = np.array(
            [[cfg.hip_x, cfg.hip_y], [cfg.hip_x, cfg.hip_y], [-cfg.hip_x, cfg.hip_y], [-cfg.hip_x, cfg.hip_y]]
        )
        ib = cfg.body_mass * (cfg.body_length**2 + cfg.body_height**2) / 12.0
        iu = cfg.upper_mass * (cfg.upper_length**2 + cfg.upper_width**2) / 12.0
        il = cfg.lower_mass * (cfg.lower_length**2 + cfg.lower_width**2) / 12.0
        pts = [(SEG_UPPER, cfg.upper_length)]  # knee
        if cfg.shin_point:
            pts.append((SEG_LOWER, 0.5 * cfg.lower_length))
        pts.append((SEG_LOWER, cfg.lower_length))  # foot
        leg_points = np.array(pts, dtype=np.float64)
        xs = np.linspace(-cfg.body_length / 2, cfg.body_length / 2, cfg.body_points_per_edge)
        hy = cfg.body_height / 2
        body_points = np.concatenate([np.stack([xs, np.full_like(xs, -hy)], 1), np.stack([xs, np.full_like(xs, hy)], 1)])
        return cls(
            config=cfg,
            hips=hips,
            body_inertia=ib,
            upper_inertia=iu,
            lower_inertia=il,
            leg_points=leg_points,
            body_points=body_points,
            lower_point_mask=leg_points[:, 0] == SEG_LOWER,
        )

    @property
    def n_leg_points(self) -> int:
        return len(self.leg_points)

    @property
    def n_body_points(self) -> int:
        return len(self.body_points)

    @property
    def n_contact_points(self) -> int:
        """Leg points of all legs (leg-major) followed by the body points."""
        return N_LEGS * self.n_leg_points + self.n_body_points

    # ------------------------------------------------------------------
    # NumPy kinematics
    # ------------------------------------------------------------------
    def forward_kinematics(self, q: np.ndarray) -> Dict[str, np.ndarray]:
        """World positions of the robot's points.

        Returns a dict with ``hip``, ``knee``, ``foot`` of shape (n, 4, 2), ``upper_com`` and
        ``lower_com`` (n, 4, 2), ``body_corners`` (n, 4, 2) (counter-clockwise from rear-bottom)
        and the absolute link angles ``upper_angle``, ``lower_angle`` (n, 4).
        """
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        cfg = self.config
        X = q[:, None, 0:2]
        th = q[:, 2]
        c, s = np.cos(th), np.sin(th)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (n, 2, 2)
        hip = X + np.einsum("nij,kj->nki", rot, self.hips)
        a = q[:, 3::2]
        b = q[:, 4::2]
        phi1 = th[:, None] + a
        phi2 = phi1 + b
        u1 = np.stack([np.sin(phi1), -np.cos(phi1)], -1)
        u2 = np.stack([np.sin(phi2), -np.cos(phi2)], -1)
        knee = hip + cfg.upper_length * u1
        foot = knee + cfg.lower_length * u2
        L, H = cfg.body_length / 2, cfg.body_height / 2
        corners_b = np.array([[-L, -H], [L, -H], [L, H], [-L, H]])
        corners = X + np.einsum("nij,kj->nki", rot, corners_b)
        return dict(
            hip=hip, knee=knee, foot=foot,
            upper_com=hip + 0.5 * cfg.upper_length * u1,
            lower_com=knee + 0.5 * cfg.lower_length * u2,
            body_corners=corners, upper_angle=phi1, lower_angle=phi2,
        )

    def _link_velocities(self, q, qd):
        """Centre-of-mass velocities and angular velocities of all 9 links."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        qd = np.atleast_2d(np.asarray(qd, dtype=np.float64))
        fk = self.forward_kinematics(q)
        X = q[:, None, 0:2]

        def perp(v):
            return np.stack([-v[..., 1], v[..., 0]], -1)

        vX = qd[:, None, 0:2]
        w0 = qd[:, 2][:, None]
        w1 = w0 + qd[:, 3::2]
        w2 = w1 + qd[:, 4::2]
        hip, knee = fk["hip"], fk["knee"]
        cu, cl = fk["upper_com"], fk["lower_com"]
        vu = vX + w0[..., None] * perp(hip - X) + w1[..., None] * perp(cu - hip)
        vl = vX + w0[..., None] * perp(hip - X) + w1[..., None] * perp(knee - hip) + w2[..., None] * perp(cl - knee)
        return fk, vu, vl, w0[:, 0], w1, w2

    def energy(self, q, qd) -> Dict[str, np.ndarray]:
        """Kinetic and gravitational potential energy (J) of each env, shape (n,)."""
        cfg = self.config
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        qd = np.atleast_2d(np.asarray(qd, dtype=np.float64))
        fk, vu, vl, w0, w1, w2 = self._link_velocities(q, qd)
        ke = 0.5 * cfg.body_mass * np.sum(qd[:, 0:2] ** 2, -1) + 0.5 * self.body_inertia * w0**2
        ke = ke + np.sum(0.5 * cfg.upper_mass * np.sum(vu**2, -1) + 0.5 * self.upper_inertia * w1**2, -1)
        ke = ke + np.sum(0.5 * cfg.lower_mass * np.sum(vl**2, -1) + 0.5 * self.lower_inertia * w2**2, -1)
        g = -cfg.gravity
        pe = g * (cfg.body_mass * q[:, 1] + np.sum(cfg.upper_mass * fk["upper_com"][..., 1] + cfg.lower_mass * fk["lower_com"][..., 1], -1))
        return dict(kinetic=ke, potential=pe, total=ke + pe)

    def momentum(self, q, qd) -> Dict[str, np.ndarray]:
        """Linear momentum (n, 2) and angular momentum about the world origin (n,)."""
        cfg = self.config
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        qd = np.atleast_2d(np.asarray(qd, dtype=np.float64))
        fk, vu, vl, w0, w1, w2 = self._link_velocities(q, qd)
        vb = qd[:, 0:2]
        P = cfg.body_mass * vb + np.sum(cfg.upper_mass * vu + cfg.lower_mass * vl, 1)

        def cross(r, v):
            return r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]

        L = cfg.body_mass * cross(q[:, 0:2], vb) + self.body_inertia * w0
        L = L + np.sum(cfg.upper_mass * cross(fk["upper_com"], vu) + self.upper_inertia * w1, -1)
        L = L + np.sum(cfg.lower_mass * cross(fk["lower_com"], vl) + self.lower_inertia * w2, -1)
        return dict(linear=P, angular=L)

    def centre_of_mass(self, q) -> np.ndarray:
        cfg = self.config
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        fk = self.forward_kinematics(q)
        tot = cfg.body_mass * q[:, 0:2] + np.sum(cfg.upper_mass * fk["upper_com"] + cfg.lower_mass * fk["lower_com"], 1)
        return tot / cfg.total_mass

    def stance_q(self, hip: float, knee: float, height_above: float = 0.0, x: float = 0.0, ground: float = 0.0) -> np.ndarray:
        """A level pose with every hip at ``hip`` and every knee at ``knee`` whose lowest foot
        is ``height_above`` metres over a flat ground at height ``ground``; shape (11,)."""
        q = np.zeros(N_Q)
        q[0] = x
        q[3::2] = hip
        q[4::2] = knee
        fk = self.forward_kinematics(q)
        q[1] = ground + height_above - fk["foot"][0, :, 1].min()
        return q

