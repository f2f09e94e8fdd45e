#!/usr/bin/env python3
"""A minimal PX4 played with pymavlink, for edge/tests/px4_conformance.rs.

It speaks MAVLink 2 over UDP on 127.0.0.1 as system 1, component 1
(MAV_COMP_ID_AUTOPILOT1): heartbeats with PX4 custom modes, LOCAL_POSITION_NED
and ATTITUDE_QUATERNION at 20 Hz, COMMAND_ACKs according to a scenario. It
records every message it receives with a monotonic timestamp and, when its
stdin closes (or after --max-seconds), prints one JSON report on stdout.

Scenarios:
  accept         ACK everything PX4 would accept. OFFBOARD is refused unless a
                 setpoint arrived in the last 0.5 s; take-off is refused while
                 disarmed. Also sends noise: a garbage datagram, an
                 ardupilotmega-only message, a GCS heartbeat (system 255) and a
                 DENIED ack addressed to system 42 before the real arming ack.
  deny-arm-once  The first arming request is DENIED, the rest as in accept.
  silent-arm     Arming requests are never acknowledged.
  link-gap       Vehicle heartbeats stop from 1 s to 5 s after the peer is
                 known (telemetry and GCS heartbeats continue).

Connection:
  --connect HOST:PORT  send to the Rust side (it runs udpin)
  --listen             bind an ephemeral port, print "PORT <n>" first, and
                       reply to whoever sends (the Rust side runs udpout)
"""

import argparse
import json
import math
import os
import select
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as apm  # noqa: E402
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD = 3, 4, 6
SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_RTL, SUB_AUTO_LAND = 2, 3, 5, 6

# The pose this vehicle reports (local NED): 10 m north, 5 m east, 3 m up,
# moving north 1 m/s, east 2 m/s, up 0.5 m/s, heading 0.3 rad east of north.
POSITION_NED = (10.0, 5.0, -3.0)
VELOCITY_NED = (1.0, 2.0, -0.5)
YAW_NED = 0.3


class Sender:
    """File-like object pymavlink writes packed frames to."""

    def __init__(self, sock):
        self.sock = sock
        self.peer = None
        self.sent = 0

    def write(self, data):
        if self.peer is not None:
            try:
                self.sock.sendto(bytes(data), self.peer)
                self.sent += 1
            except OSError:  # a full buffer or an unreachable peer: UDP drops
                pass


def custom_mode(main, sub=0):
    return (main << 16) | (sub << 24)


class Vehicle:
    def __init__(self, scenario, sock, peer):
        self.scenario = scenario
        self.t0 = time.monotonic()
        self.out = Sender(sock)
        self.out.peer = peer
        self.mav = mav2.MAVLink(self.out, srcSystem=1, srcComponent=1)
        self.gcs = mav2.MAVLink(self.out, srcSystem=255, srcComponent=190)
        self.apm = apm.MAVLink(self.out, srcSystem=1, srcComponent=1)
        self.parser = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser.robust_parsing = True
        self.armed = False
        self.mode = custom_mode(MAIN_POSCTL)
        self.takeoff_until = None
        self.peer_known_at = self.now() if peer is not None else None
        self.noise_sent = False
        self.arm_requests = 0
        self.next_heartbeat = 0.0
        self.next_gcs_heartbeat = 0.0
        self.next_telemetry = 0.0
        self.last_setpoint_t = None
        # What is reported.
        self.heartbeats = []
        self.setpoints = []
        self.commands = []
        self.other = {}
        self.bad_data = 0

    def now(self):
        return time.monotonic() - self.t0

    # ------------------------------------------------------------- receive

    def on_datagram(self, data, sender):
        if self.out.peer is None or sender != self.out.peer:
            self.out.peer = sender
            if self.peer_known_at is None:
                self.peer_known_at = self.now()
        t = self.now()
        try:
            messages = self.parser.parse_buffer(data) or []
        except Exception:  # a frame pymavlink cannot parse is a finding
            self.bad_data += 1
            return
        for msg in messages:
            name = msg.get_type()
            if name == "BAD_DATA":
                self.bad_data += 1
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if name == "HEARTBEAT":
                self.heartbeats.append(
                    {"t": t, "src": src, "type": msg.type, "autopilot": msg.autopilot,
                     "mavlink2": msg.get_msgbuf()[0] == 0xFD}
                )
            elif name == "SET_POSITION_TARGET_LOCAL_NED":
                self.last_setpoint_t = t
                values = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                          msg.afx, msg.afy, msg.afz, msg.yaw]
                self.setpoints.append(
                    {"t": t, "src": src, "type_mask": msg.type_mask,
                     "frame": msg.coordinate_frame,
                     "target": (msg.target_system, msg.target_component),
                     "finite": all(math.isfinite(v) for v in values),
                     "position": (msg.x, msg.y, msg.z), "yaw": msg.yaw}
                )
            elif name == "COMMAND_LONG":
                self.on_command(t, src, msg)
            else:
                self.other[name] = self.other.get(name, 0) + 1

    def on_command(self, t, src, msg):
        record = {
            "t": t, "src": src, "command": msg.command, "confirmation": msg.confirmation,
            "params": [msg.param1, msg.param2, msg.param3, msg.param4,
                       msg.param5, msg.param6, msg.param7],
            "target": (msg.target_system, msg.target_component), "result": None,
        }
        self.commands.append(record)
        result = self.decide(msg)
        if result is None:
            return
        record["result"] = result
        self.mav.command_ack_send(msg.command, result, 0, 0, src[0], src[1])

    def decide(self, msg):
        """The MAV_RESULT for a command, or None to stay silent."""
        accepted = mav2.MAV_RESULT_ACCEPTED
        if msg.command == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                self.arm_requests += 1
                if self.scenario == "silent-arm":
                    return None
                if self.scenario == "deny-arm-once" and self.arm_requests == 1:
                    return mav2.MAV_RESULT_DENIED
                if self.scenario == "accept" and self.arm_requests == 1:
                    # Someone else's refusal: the Rust side must ignore it.
                    self.mav.command_ack_send(
                        msg.command, mav2.MAV_RESULT_DENIED, 0, 0, 42, 191)
                self.armed = True
            else:
                self.armed = False
            return accepted
        if msg.command == mav2.MAV_CMD_DO_SET_MODE:
            main, sub = int(msg.param2), int(msg.param3)
            if main == MAIN_OFFBOARD:
                fresh = (self.last_setpoint_t is not None
                         and self.now() - self.last_setpoint_t < 0.5)
                if not fresh:
                    return mav2.MAV_RESULT_TEMPORARILY_REJECTED
            self.mode = custom_mode(main, sub)
            return accepted
        if msg.command == mav2.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return mav2.MAV_RESULT_DENIED
            self.mode = custom_mode(MAIN_AUTO, SUB_AUTO_TAKEOFF)
            self.takeoff_until = self.now() + 0.5
            return accepted
        if msg.command == mav2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.mode = custom_mode(MAIN_AUTO, SUB_AUTO_RTL)
            return accepted
        if msg.command == mav2.MAV_CMD_NAV_LAND:
            self.mode = custom_mode(MAIN_AUTO, SUB_AUTO_LAND)
            return accepted
        return mav2.MAV_RESULT_UNSUPPORTED

    # ---------------------------------------------------------------- send

    def in_gap(self, t):
        if self.scenario != "link-gap" or self.peer_known_at is None:
            return False
        return 1.0 <= t - self.peer_known_at < 5.0

    def tick(self):
        if self.out.peer is None:
            return
        t = self.now()
        if self.takeoff_until is not None and t >= self.takeoff_until:
            self.takeoff_until = None
            self.mode = custom_mode(MAIN_AUTO, SUB_AUTO_LOITER)
        if not self.noise_sent:
            self.noise_sent = True
            self.out.write(b"\xfd\x09not mavlink at all")
            self.apm.ahrs_send(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if t >= self.next_heartbeat:
            self.next_heartbeat = t + 0.5
            if not self.in_gap(t):
                base = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if self.armed:
                    base |= mav2.MAV_MODE_FLAG_SAFETY_ARMED
                self.mav.heartbeat_send(
                    mav2.MAV_TYPE_QUADROTOR, mav2.MAV_AUTOPILOT_PX4, base, self.mode,
                    mav2.MAV_STATE_ACTIVE if self.armed else mav2.MAV_STATE_STANDBY)
        if t >= self.next_gcs_heartbeat:
            self.next_gcs_heartbeat = t + 1.0
            self.gcs.heartbeat_send(
                mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, mav2.MAV_STATE_ACTIVE)
        if t >= self.next_telemetry:
            self.next_telemetry = t + 0.05
            boot_ms = int(t * 1000) & 0xFFFFFFFF
            self.mav.local_position_ned_send(boot_ms, *POSITION_NED, *VELOCITY_NED)
            self.mav.attitude_quaternion_send(
                boot_ms, math.cos(YAW_NED / 2), 0.0, 0.0, math.sin(YAW_NED / 2),
                0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0])

    # -------------------------------------------------------------- report

    def report(self):
        times = [s["t"] for s in self.setpoints]
        rate = None
        if len(times) >= 2 and times[-1] > times[0]:
            rate = (len(times) - 1) / (times[-1] - times[0])
        ours = [h for h in self.heartbeats if tuple(h["src"]) == (1, 191)]
        span = (ours[-1]["t"] - ours[0]["t"]) if len(ours) >= 2 else 0.0
        return {
            "scenario": self.scenario,
            "duration_s": self.now(),
            "bad_data": self.bad_data,
            "heartbeats": {
                "count": len(ours),
                "rate_hz": (len(ours) - 1) / span if span > 0 else None,
                "types": sorted({h["type"] for h in ours}),
                "autopilots": sorted({h["autopilot"] for h in ours}),
                "sources": sorted({tuple(h["src"]) for h in self.heartbeats}),
                "all_mavlink2": all(h["mavlink2"] for h in ours),
            },
            "setpoints": {
                "count": len(times),
                "first_t": times[0] if times else None,
                "last_t": times[-1] if times else None,
                "rate_hz": rate,
                "type_masks": sorted({s["type_mask"] for s in self.setpoints}),
                "frames": sorted({s["frame"] for s in self.setpoints}),
                "targets": sorted({tuple(s["target"]) for s in self.setpoints}),
                "sources": sorted({tuple(s["src"]) for s in self.setpoints}),
                "non_finite": sum(1 for s in self.setpoints if not s["finite"]),
                "last_position": self.setpoints[-1]["position"] if self.setpoints else None,
                "last_yaw": self.setpoints[-1]["yaw"] if self.setpoints else None,
            },
            "commands": self.commands,
            "other": self.other,
        }


def json_safe(value):
    """JSON has no NaN: non-finite floats (legitimate in command params)
    become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", required=True,
                        choices=["accept", "deny-arm-once", "silent-arm", "link-gap"])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--connect", metavar="HOST:PORT")
    group.add_argument("--listen", action="store_true")
    parser.add_argument("--max-seconds", type=float, default=60.0)
    args = parser.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    peer = None
    if args.connect:
        host, port = args.connect.rsplit(":", 1)
        peer = (host, int(port))
    else:
        print(f"PORT {sock.getsockname()[1]}", flush=True)

    vehicle = Vehicle(args.scenario, sock, peer)
    stdin = sys.stdin.fileno()
    stdin_open = True
    deadline = time.monotonic() + args.max_seconds
    while stdin_open and time.monotonic() < deadline:
        readable, _, _ = select.select([sock, stdin], [], [], 0.002)
        if sock in readable:
            while True:
                try:
                    data, sender = sock.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable before the peer binds
                    break
                vehicle.on_datagram(data, sender)
        if stdin in readable:
            if not os.read(stdin, 4096):
                stdin_open = False
        vehicle.tick()
    print(json.dumps(json_safe(vehicle.report()), allow_nan=False), flush=True)


if __name__ == "__main__":
    main()
