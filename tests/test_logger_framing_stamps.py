"""The logger's framing check reads our publishers' payloads from their end whatever their stamps' width.

Stamps below 2³² ns pack as uint32: every stamp of the in-process executor's first 3.3 s of simulated time
(it starts at 1 s), and a source stamp from before that crossing in a message stamped after it.
"""

import msgpack
import pytest
import zmq

from passive_haptics.graph.bus import Publisher, ipc_endpoint, pack_body
from passive_haptics.messages import JointState
from passive_haptics.records.mcaplog import _tail_header, frame_header, type_key

from test_mcaplog import sample

JS = type_key("JointState")


@pytest.mark.parametrize("stamp,source", [(1_000_000_001, 1_000_000_001), (2 ** 31 + 5, 2 ** 31 + 5),
                                          (2 ** 32 - 1, 2 ** 32 - 2), (2 ** 32 + 7, 2 ** 32 - 9),
                                          (2 ** 32 + 7, 2 ** 32 + 7), (2 ** 32 - 9, 2 ** 40)])
@pytest.mark.parametrize("seq", [0, 127, 200, 65_535, 65_536, 2 ** 32 + 1])
def test_payloads_with_uint32_and_uint64_stamps_are_read_from_their_end(seq, stamp, source, tmp_path):
    pub = Publisher(zmq.Context.instance(), ipc_endpoint(str(tmp_path), "p"))
    sent = []
    pub.sock.send = lambda data, flags=0: None if flags else sent.append(data)
    pub.time_ns = lambda: stamp
    try:
        body = sample(JointState, 1)
        pub._seq["js"] = seq
        pub.publish("js", JointState, {k: v for k, v in body.items() if k not in ("seq", "stamp_ns", "source_stamp_ns")},
                    source_stamp_ns=source)
    finally:
        pub.close()
    (payload,) = sent
    msg = msgpack.unpackb(payload)
    assert (msg["seq"], msg["stamp_ns"], msg["source_stamp_ns"]) == (seq, stamp, source)
    assert _tail_header(payload, JS) == frame_header(payload, JS) == (seq, stamp)
    assert _tail_header(payload, type_key("NodeStatus")) is None
    assert frame_header(payload, type_key("NodeStatus")) is None
    for cut in (1, 3, 9):  # no longer our publishers' layout: not read from the end
        assert _tail_header(payload[:-cut], JS) is None


def test_packed_bodies_with_a_uint32_source_stamp_are_read_from_their_end():
    body = sample(JointState, 2)
    packed = pack_body(JointState, body)
    # publish_packed's tail, as bus.Publisher.publish_packed appends it, with stamps of the simulated time
    tail = b"".join((msgpack.packb(300), b"\xa8stamp_ns", msgpack.packb(2 ** 32 + 3), b"\xafsource_stamp_ns",
                     msgpack.packb(1_500_000_000)))
    payload = packed + tail
    assert msgpack.unpackb(payload)["source_stamp_ns"] == 1_500_000_000
    assert _tail_header(payload, JS) == frame_header(payload, JS) == (300, 2 ** 32 + 3)
