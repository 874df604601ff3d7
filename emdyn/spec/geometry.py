"""Numeric geometry for spec resolution: rotations and primitive-solid inertia.

Pure numpy; used while validating a spec, before any symbolic model exists.
"""

from __future__ import annotations

import math

import numpy as np

from emdyn.spec.schema import Shape


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (URDF's fixed-axis roll-pitch-yaw) [rad]."""
    # written out, with libm's sin and cos (not numpy's vectorised ones) and no BLAS
    # product, whose sums are fused differently between builds: the frame is written into
    # the generated C, which must come out the same on every machine
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def quaternion_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Rotation of the unit quaternion ``w + xi + yj + zk`` (normalised here, scaled first
    so that a tiny one, 1e-200, does not underflow to a zero norm)."""
    scale = max(abs(w), abs(x), abs(y), abs(z))
    w, x, y, z = w / scale, x / scale, y / scale, z / scale
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def shape_mass_properties(shape: Shape, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass [m] and inertia about it [kg m^2] of a uniform primitive solid.

    Parameters
    ----------
    shape : Shape
        Kind, size, long axis and centre in the body frame.
    mass : float
        [kg]

    Returns
    -------
    com : (3,) ndarray
    inertia : (3, 3) ndarray
        Diagonal in the body axes (primitives are axis-aligned).
    """
    m = mass
    if shape.kind == "box":
        lx, ly, lz = shape.size
        d = m / 12.0 * np.array([ly * ly + lz * lz, lx * lx + lz * lz, lx * lx + ly * ly])
    elif shape.kind == "sphere":
        (r,) = shape.size
        d = np.full(3, 0.4 * m * (r * r))
    elif shape.kind in ("cylinder", "rod"):
        if shape.kind == "cylinder":
            r, length = shape.size
        else:
            (length,) = shape.size
            r = 0.0
        axial = 0.5 * m * (r * r)
        transverse = m * (3 * (r * r) + length * length) / 12.0
        d = np.full(3, transverse)
        d[shape.axis] = axial
    else:  # the loader only builds the kinds above
        raise ValueError(f"unknown shape kind {shape.kind!r}")
    return np.array(shape.center, dtype=float), np.diag(d)
