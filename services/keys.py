"""Key expressions: everything lives under ``wmm/<robot>/`` (DESIGN 5, docs/services.md).

Stream names below are suffixes; `key(robot, suffix)` gives the full key expression.
"""

from __future__ import annotations

STATE = "plant/state"  # PlantState, plant -> platform, arm (and any observer)
ARM_TORQUE = "cmd/arm/torque"  # ArmTorque, arm -> plant
WHEEL_TORQUE = "cmd/wheels/torque"  # WheelTorque, platform -> admittance
WHEEL_VELOCITY = "cmd/wheels/velocity"  # WheelVelocity, admittance -> plant
VELOCITY = "vcp/Pp/velocity"  # VelocityElementMsg, platform -> arm
FORCE = "vcp/Pp/force"  # ForceElementMsg, arm -> platform
RUN = "ctl/run"  # RunControl, anyone -> every node

CONTROL_STREAMS = (STATE, ARM_TORQUE, WHEEL_TORQUE, WHEEL_VELOCITY, VELOCITY, FORCE)


def prefix(robot: str) -> str:
    return f"wmm/{robot}"


def key(robot: str, suffix: str) -> str:
    return f"wmm/{robot}/{suffix}"


def telemetry(robot: str, node: str) -> str:
    return f"wmm/{robot}/telemetry/{node}"


def gains(robot: str, node: str) -> str:
    """Gain updates (put) and the active set (queryable, get)."""
    return f"wmm/{robot}/config/{node}/gains"


def gains_ack(robot: str, node: str) -> str:
    return f"wmm/{robot}/config/{node}/gains/ack"


def status(robot: str, node: str = "*") -> str:
    """Queryable answering NodeStatus."""
    return f"wmm/{robot}/status/{node}"


def alive(robot: str, node: str = "*") -> str:
    """Liveliness token of a node (declared once its subscribers exist)."""
    return f"wmm/{robot}/node/{node}"


def stream_type(suffix: str):
    """Message class carried on a control stream."""
    from services import messages as m

    return {
        STATE: m.PlantState,
        ARM_TORQUE: m.ArmTorque,
        WHEEL_TORQUE: m.WheelTorque,
        WHEEL_VELOCITY: m.WheelVelocity,
        VELOCITY: m.VelocityElementMsg,
        FORCE: m.ForceElementMsg,
        RUN: m.RunControl,
    }[suffix]
