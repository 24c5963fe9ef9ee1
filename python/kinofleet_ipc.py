"""kinofleet's iceoryx2 messages for Python clients: vehicle drivers and dashboards.

The ctypes structures below mirror the Rust messages of `shared/src/ipc/messages.rs` field
for field (`#[repr(C)]`), and carry the same iceoryx2 type names, so a Python process can
subscribe to a robot's setpoints, publish its state and read the executor's status beside
the Rust processes, zero-copy. `python3 kinofleet_ipc.py --layout` prints every structure's
size, alignment and field offsets and sizes; kinofleet's test suite checks them against the Rust types
(`tests/tests/python_client.rs`), so a layout change cannot silently break a client.

The services need the `iceoryx2` package of the same version as kinofleet's
(`pip install iceoryx2==0.10.0`); the layouts themselves need only the standard library.
"""

import ctypes
import json
import sys

#: The `version` every message carries.
MESSAGE_VERSION = 3
#: Robots per fleet (the length of the status arrays).
MAX_ROBOTS = 64
#: The subscriber buffer of a setpoint service (must match to open it).
SETPOINT_BUFFER = 256

#: `Setpoint.flags`: an unreleased gate holds this robot (a hold, not a lag or a fault).
SETPOINT_HELD = 1
#: `State.flags`: the robot has reached its goal and stopped.
STATE_ARRIVED = 1
#: `State.flags`: the vehicle stopped on its own (a safety field, an e-stop, a drive fault).
STATE_FAULT = 2
#: `ExecutorStatus.flags`: the executor's last status (its loop has ended).
EXECUTOR_FINAL = 1
#: `ExecutorStatus.flags`: the fleet is paused.
EXECUTOR_PAUSED = 2

_u32, _u64, _f32, _f64 = ctypes.c_uint32, ctypes.c_uint64, ctypes.c_float, ctypes.c_double


class Setpoint(ctypes.Structure):
    """One robot's commanded motion at one executor tick (`kinofleet::SetpointV5`)."""

    _fields_ = [
        ("version", _u32),
        ("robot", _u32),
        ("flags", _u32),
        ("schedule_id", _u64),
        ("tick", _u64),
        ("stamp_ns", _u64),
        ("sent_ns", _u64),
        ("t", _f64),
        ("s", _f64),
        ("v", _f64),
        ("a", _f64),
        ("pose", _f64 * 3),
        ("curvature", _f64),
        ("valid_until_ns", _u64),
        ("v_max", _f64),
        ("a_max", _f64),
        ("d_max", _f64),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name of the Rust message."""
        return "kinofleet::SetpointV5"


class State(ctypes.Structure):
    """The state a robot endpoint reports (`kinofleet::StateV3`)."""

    _fields_ = [
        ("version", _u32),
        ("flags", _u32),
        ("stamp_ns", _u64),
        ("schedule_id", _u64),
        ("s", _f64),
        ("v", _f64),
        ("pose", _f64 * 3),
        ("tracking_error", _f64),
        ("following_s", _f64),
        ("following_v", _f64),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name of the Rust message."""
        return "kinofleet::StateV3"


class ExecutorStatus(ctypes.Structure):
    """The executor's status, a few times per second (`kinofleet::ExecutorStatusV8`)."""

    _fields_ = [
        ("version", _u32),
        ("robot_count", _u32),
        ("schedule_id", _u64),
        ("ticks", _u64),
        ("stamp_ns", _u64),
        ("progress", _f32 * MAX_ROBOTS),
        ("jitter_ns", _u64 * 4),
        ("compute_ns", _u64 * 4),
        ("overruns", _u64),
        ("skipped", _u64),
        ("period_ns", _u64),
        ("rejected_schedules", _u64),
        ("unsent_setpoints", _u64),
        ("refused_takeovers", _u64),
        ("last_refused_schedule", _u64),
        ("last_refusal", _u32),
        ("last_refusal_robot", _u32),
        ("last_refusal_by", _f64),
        ("flags", _u64),
        ("delay", _f32 * MAX_ROBOTS),
        ("holds", _u32 * MAX_ROBOTS),
        ("held_mask", _u64),
        ("lost_mask", _u64),
        ("rest_s", _f32 * MAX_ROBOTS),
        ("off_schedule_mask", _u64),
        ("held_back_mask", _u64),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name of the Rust message."""
        return "kinofleet::ExecutorStatusV8"


MESSAGES = (Setpoint, State, ExecutorStatus)


def setpoint_service_name(prefix, robot):
    """The service a robot's setpoints are published on."""
    return f"kinofleet/{prefix}/robot/{robot}/setpoint"


def state_service_name(prefix, robot):
    """The service a robot's endpoint publishes its state on."""
    return f"kinofleet/{prefix}/robot/{robot}/state"


def status_service_name(prefix):
    """The service the executor publishes its status on."""
    return f"kinofleet/{prefix}/executor/status"


def open_node():
    """An iceoryx2 node on the default configuration (kinofleet's, unless
    KINOFLEET_IOX2_CONFIG names another: then pass the same to iceoryx2 yourself)."""
    import iceoryx2 as iox

    return iox.NodeBuilder.new().create(iox.ServiceType.Ipc)


def _service(node, name, message):
    import iceoryx2 as iox

    return node.service_builder(iox.ServiceName.new(name)).publish_subscribe(message)


def setpoint_service(node, prefix, robot):
    """A robot's setpoint service, with the executor's settings."""
    return (
        _service(node, setpoint_service_name(prefix, robot), Setpoint)
        .max_publishers(1)
        .subscriber_max_buffer_size(SETPOINT_BUFFER)
        .open_or_create()
    )


def state_service(node, prefix, robot):
    """A robot's state service, with the executor's settings."""
    return (
        _service(node, state_service_name(prefix, robot), State)
        .max_publishers(1)
        .history_size(1)
        .subscriber_max_buffer_size(16)
        .open_or_create()
    )


def status_service(node, prefix):
    """The executor's status service, with its settings."""
    return (
        _service(node, status_service_name(prefix), ExecutorStatus)
        .max_publishers(1)
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .open_or_create()
    )


def layout():
    """Every message's size, alignment, and each field's offset and size (what the Rust
    test compares)."""
    out = {}
    for message in MESSAGES:
        out[message.type_name()] = {
            "size": ctypes.sizeof(message),
            "align": ctypes.alignment(message),
            "fields": {
                name: [getattr(message, name).offset, getattr(message, name).size]
                for name, _ in message._fields_
            },
        }
    return out


if __name__ == "__main__":
    if sys.argv[1:] == ["--layout"]:
        print(json.dumps(layout(), indent=1, sort_keys=True))
    else:
        print(__doc__)
