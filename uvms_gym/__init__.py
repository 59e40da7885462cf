"""uvms-gym: a fast, physically faithful underwater vehicle-manipulator simulator.

``uvms_gym.Model`` is the native (Rust) model of a UVMS: see ``uvms_gym/_core.pyi`` for
every method's shapes and frames. ``import uvms_gym`` registers the Gymnasium
environments ``UVMS-v0`` (the paper's planar system) and ``UVMS6DOF-v0``.

Conventions: SI units and radians; earth frame NED (z down); body frame at the vehicle's
centre of buoyancy (x forward, y starboard, z down); zeta = [nu_free (body frame), qdot].
"""

from uvms_gym._core import PRESETS, Model
from uvms_gym.registration import register_envs

register_envs()

__all__ = ["Model", "PRESETS"]
__version__ = "0.1.0"
