"""MJCF names, in one place.  Looked up once when a team is built, never in a hot path."""

AIRFRAME_BODY = "quad"
ROTOR_COUNT = 4


def quad_prefix(i: int) -> str:
    """Namespace of quadrotor ``i`` (0-based) in a composed team: ``quad{i}/``."""
    return f"quad{i}/"


def thrust_actuator(k: int) -> str:
    """Actuator of rotor ``k`` (0-based) inside one airframe: ``thrust1..4``."""
    return f"thrust{k + 1}"


def rotor_site(k: int) -> str:
    """Site of rotor ``k`` (0-based): ``rotor1..4``."""
    return f"rotor{k + 1}"


def rotor_geom(k: int) -> str:
    """Visual disc of rotor ``k`` (0-based), the geom that turns red after a fault."""
    return f"rotor{k + 1}_disc"
