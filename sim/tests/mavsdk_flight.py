#!/usr/bin/env python3
"""MAVSDK (PyPI `mavsdk`, the native binding, v4) flies the simulated vehicle.

Usage: mavsdk_flight.py PORT  -- listens on udpin://127.0.0.1:PORT, where the
simulator sends. Arms, takes off, starts offboard, flies to a position
setpoint, lands, and prints one JSON report on stdout. Exits non-zero on the
first failure, with the step that failed.
"""

import json
import sys
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, PositionNedYaw
from mavsdk.plugins.telemetry import Telemetry


def wait(pred, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise SystemExit(f"timed out after {timeout_s} s waiting for {what}")


def main():
    port = int(sys.argv[1])
    report = {"steps": []}
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    result = mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    report["connection"] = str(result)
    system = mavsdk.first_autopilot(20.0)
    if system is None:
        raise SystemExit("no autopilot within 20 s")
    report["steps"].append("discovered")
    action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)

    action.arm()
    wait(telemetry.armed, 5, "armed")
    report["steps"].append("armed")
    action.takeoff()
    wait(lambda: telemetry.position_velocity_ned().position.down_m < -2.0, 20, "take-off climb")
    report["steps"].append("took off")

    here = telemetry.position_velocity_ned().position
    offboard.set_position_ned(PositionNedYaw(here.north_m, here.east_m, here.down_m, 0.0))
    # MAVSDK keeps streaming the setpoint (20 Hz). The simulator, like the
    # Fly0 rule, accepts OFFBOARD after >= 1 s of stream (PX4 itself only
    # needs a recent setpoint); PX4's offboard examples stream first too.
    time.sleep(1.5)
    offboard.start()
    report["steps"].append("offboard")
    goal = (4.0, 2.0, -3.0)
    offboard.set_position_ned(PositionNedYaw(goal[0], goal[1], goal[2], 0.0))

    def at_goal():
        p = telemetry.position_velocity_ned().position
        return (abs(p.north_m - goal[0]) < 0.3 and abs(p.east_m - goal[1]) < 0.3
                and abs(p.down_m - goal[2]) < 0.3)

    wait(at_goal, 25, "the position setpoint")
    report["flight_mode_at_goal"] = telemetry.flight_mode().name
    p = telemetry.position_velocity_ned().position
    report["position_at_goal"] = [p.north_m, p.east_m, p.down_m]
    report["steps"].append("at goal")

    action.land()
    wait(lambda: not telemetry.armed(), 40, "landing and disarm")
    p = telemetry.position_velocity_ned().position
    report["position_landed"] = [p.north_m, p.east_m, p.down_m]
    report["steps"].append("landed")
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
