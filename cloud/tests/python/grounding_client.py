"""A grounding query sent exactly as proto/README.md documents it, with the
PyPI eclipse-zenoh client. Prints the decoded reply as one JSON line.

usage: grounding_client.py PORT JPEG_PATH [ATTACHMENT_JSON]
"""
import json
import sys
import time

import zenoh

port, jpeg_path = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
conf.insert_json5("scouting/multicast/enabled", "false")

jpeg = open(jpeg_path, "rb").read()
meta = {
    "v": 1, "uav": "uav-py", "request_id": 7,
    "clause": "fly to the front of the red car", "between": None,
    "image": {"width": 896, "height": 896, "encoding": "jpeg"},
    "capture_stamp_nanos": 0, "budget_ms": 3000,
}
attachment = sys.argv[3] if len(sys.argv) > 3 else json.dumps(meta)

with zenoh.open(conf) as session:
    deadline = time.time() + 15
    while time.time() < deadline:
        replies = session.get("fly0/uav/uav-py/grounding", payload=jpeg,
                              attachment=attachment, timeout=5.0)
        for reply in replies:
            if reply.ok is not None:
                print(json.dumps(json.loads(reply.ok.payload.to_bytes())))
                sys.exit(0)
            print("error:", reply.err.payload.to_string(), file=sys.stderr)
            sys.exit(1)
        time.sleep(0.1)
print("no reply", file=sys.stderr)
sys.exit(2)
