"""uvms-gym: a fast, physically faithful underwater vehicle-manipulator simulator.

``uvms_gym.Model`` is the native (Rust) model of a UVMS: see ``uvms_gym/_core.pyi`` for
every method's shapes and frames. Conventions: SI units and radians; earth frame NED
(z down); body frame at the vehicle's centre of buoyancy (x forward, y starboard, z down);
generalised velocity zeta = [nu_free (body frame), qdot].
"""

from uvms_gym._core import PRESETS, Model

__all__ = ["Model", "PRESETS"]
__version__ = "0.1.0"
