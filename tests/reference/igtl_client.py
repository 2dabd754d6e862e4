"""Reference OpenIGTLink client for crates/igtl/tests/pyigtl.rs: pyigtl (PyPI, an independent
implementation) connects to magtrack's TRANSFORM server and prints each TRANSFORM message it gets
from one device as a JSON line on stdout:

    {"device_name": ..., "message_type": "TRANSFORM", "header_version": 1,
     "timestamp": <seconds since 1970>, "matrix": [[4 numbers] x 4]}

pyigtl keeps only the latest message per device, so the lines are samples of the stream, not every
message. Exits 0 after --count messages, 1 if --timeout seconds pass first.

    python igtl_client.py --host 127.0.0.1 --port 18944 --device MagnetToTracker --count 20
"""

import argparse
import json
import socket
import sys
import time

import pyigtl


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=18944)
    parser.add_argument("--device", default="MagnetToTracker")
    parser.add_argument("--count", type=int, default=1, help="messages to print before exiting")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds in all")
    args = parser.parse_args()

    deadline = time.monotonic() + args.timeout
    client = pyigtl.OpenIGTLinkClient(host=args.host, port=args.port)
    received = 0
    try:
        while received < args.count:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            message = client.wait_for_message(args.device, timeout=remaining)
            if message is None:
                break
            if message.message_type != "TRANSFORM":
                continue
            line = {
                "device_name": message.device_name,
                "message_type": message.message_type,
                "header_version": message.header_version,
                "timestamp": message.timestamp,
                "matrix": message.matrix.tolist(),
            }
            print(json.dumps(line), flush=True)
            received += 1
    finally:
        # stop() waits for pyigtl's receive thread, which looks for the request only when a read
        # times out (10 ms): under a stream faster than that it would wait for ever. Shutting
        # the socket down first ends the read at once, whatever the stream's rate.
        if client.socket is not None:
            try:
                client.socket.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        client.stop()
    if received < args.count:
        print(
            f"igtl_client.py: {received} of {args.count} TRANSFORM messages from "
            f"{args.device!r} at {args.host}:{args.port} within {args.timeout} s",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
