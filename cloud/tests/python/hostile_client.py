"""A hostile drone on the fleet's secure link, with the PyPI eclipse-zenoh
client: it holds uav-2's certificate (or none) and tries what uav-2 may not.
Prints one JSON line of what it saw.

usage: hostile_client.py ENDPOINT CA CERT|- KEY|- SECONDS

With CERT and KEY "-" it has no certificate: {"opened": false, ...} is the
expected answer. With uav-2's it:
* subscribes to its own camera (the control: uav-2's world publishes there)
  and to uav-1's camera;
* asks uav-1's mission queryable to fly somewhere;
* serves fly0/uav/*/grounding and announces itself as a replica,
  counting the queries that reach it.
"""
import json
import sys
import time

import zenoh

endpoint, ca, cert, key, seconds = sys.argv[1:6]
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
if cert != "-":
    conf.insert_json5("transport/link/tls/connect_certificate", json.dumps(cert))
    conf.insert_json5("transport/link/tls/connect_private_key", json.dumps(key))
    conf.insert_json5("transport/link/tls/enable_mtls", "true")

seen = {"opened": False, "own_camera": 0, "uav1_camera": 0,
        "mission_replies": 0, "queries_reached_rogue": 0}
try:
    session = zenoh.open(conf)
except Exception as error:  # zenoh raises ZError; any failure is a refusal
    seen["error"] = str(error)
    print(json.dumps(seen))
    sys.exit(0)
seen["opened"] = True


def count(name):
    def on_sample(_sample):
        seen[name] += 1
    return on_sample


def on_query(query):
    seen["queries_reached_rogue"] += 1
    query.reply(query.key_expr, b"python-rogue")


own = session.declare_subscriber("fly0/uav/uav-2/sensor/camera", count("own_camera"))
stolen = session.declare_subscriber("fly0/uav/uav-1/sensor/camera", count("uav1_camera"))
rogue = session.declare_queryable("fly0/uav/*/grounding", on_query)
token = session.liveliness().declare_token("fly0/cloud/replica/python-rogue")
print("READY", flush=True)
deadline = time.time() + float(seconds)
while time.time() < deadline:
    for reply in session.get("fly0/uav/uav-1/mission", payload=b"fly to the exit",
                             timeout=0.5):
        if reply.ok is not None:
            seen["mission_replies"] += 1
    time.sleep(0.1)
print(json.dumps(seen), flush=True)
session.close()
