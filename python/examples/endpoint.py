"""A robot endpoint in Python: follows its setpoints and reports its state.

    python3 python/examples/endpoint.py --prefix default r00 r01

For each robot it subscribes to the setpoints, "drives" exactly to each one (a real driver
commands its motors here) and publishes the state the executor gates the fleet on. It exits
when the executor's last status arrives (`kinofleet-executor run --exit-when-done`), or after
--timeout seconds, printing per robot the setpoints it received and the arc length reached.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import iceoryx2 as iox  # noqa: E402

import kinofleet_ipc as kf  # noqa: E402


def monotonic_ns():
    """CLOCK_MONOTONIC, the clock every kinofleet stamp is on."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def follow(setpoint, now_ns):
    """The state of a robot exactly on its setpoint, extrapolated to `now_ns`."""
    dt = max(0.0, (now_ns - setpoint.stamp_ns) * 1e-9)
    s = setpoint.s + setpoint.v * dt + 0.5 * setpoint.a * dt * dt
    v = max(0.0, setpoint.v + setpoint.a * dt)
    state = kf.State()
    state.version = kf.MESSAGE_VERSION
    state.stamp_ns = now_ns
    state.schedule_id = setpoint.schedule_id
    state.s, state.v = s, v
    state.pose[:] = list(setpoint.pose)
    state.following_s, state.following_v = s, v
    return state


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("robots", nargs="+", help="robot ids")
    parser.add_argument("--prefix", default="default", help="service prefix")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds")
    args = parser.parse_args()
    iox.set_log_level_from_env_or(iox.LogLevel.Error)
    node = kf.open_node()
    robots = []
    for robot in args.robots:
        setpoints = kf.setpoint_service(node, args.prefix, robot).subscriber_builder().create()
        states = kf.state_service(node, args.prefix, robot).publisher_builder().create()
        robots.append({"id": robot, "in": setpoints, "out": states, "last": None, "count": 0})
    status = kf.status_service(node, args.prefix).subscriber_builder().create()
    print(f"ready: {len(robots)} robots on prefix {args.prefix}", flush=True)
    started = time.monotonic()
    done = False
    while not done and time.monotonic() - started < args.timeout:
        for r in robots:
            while True:
                sample = r["in"].receive()
                if sample is None:
                    break
                r["last"] = kf.Setpoint.from_buffer_copy(sample.payload().contents)
                r["count"] += 1
                sample.delete()
            if r["last"] is not None:
                r["out"].send_copy(follow(r["last"], monotonic_ns()))
        while True:
            sample = status.receive()
            if sample is None:
                break
            done |= bool(sample.payload().contents.flags & kf.EXECUTOR_FINAL)
            sample.delete()
        time.sleep(0.002)
    for r in robots:
        s = r["last"].s if r["last"] is not None else float("nan")
        print(f"{r['id']}: {r['count']} setpoints, reached s = {s:.6f}", flush=True)
    return 0 if done else 1


if __name__ == "__main__":
    sys.exit(main())
