"""CURVE with a ZAP allow-list on 127.0.0.1 (sockets, no graph): an admitted key receives and injects; an
unknown key and a plain-tcp peer receive nothing and inject nothing. Bounded polls, no timed asserts."""

import os
import socket

import pytest
import zmq

from passive_haptics.graph.auth import create_keypair, curve_client, curve_server, list_keys, load_secret, start_authenticator


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def keys(tmp_path):
    pairs = {n: create_keypair(str(tmp_path / "keys"), n) for n in ("graph", "peer", "stranger")}
    allowed = tmp_path / "allowed"
    allowed.mkdir()
    (allowed / "peer.key").write_text(open(pairs["peer"].public_file).read())  # only the peer is admitted
    return {n: load_secret(k.secret_file) for n, k in pairs.items()}, str(allowed)


def test_keys_are_listed_and_never_overwritten(tmp_path):
    d = str(tmp_path / "k")
    k = create_keypair(d, "graph")
    assert [x.name for x in list_keys(d)] == ["graph"] and list_keys(d)[0].public_key == k.public_key
    assert oct(os.stat(k.secret_file).st_mode & 0o777) == "0o600"
    with pytest.raises(FileExistsError):
        create_keypair(d, "graph")
    with pytest.raises(ValueError):
        create_keypair(d, "../x")


def test_only_the_admitted_key_receives_and_injects(keys):
    (pairs, allowed) = keys
    server_ctx, client_ctx = zmq.Context(), zmq.Context()
    auth = start_authenticator(server_ctx, allowed)
    socks = []
    try:
        gpub, gsec = pairs["graph"]
        out_port, in_port = free_port(), free_port()
        xpub = server_ctx.socket(zmq.XPUB)
        curve_server(xpub, gpub, gsec)
        xpub.bind(f"tcp://127.0.0.1:{out_port}")
        sub_in = server_ctx.socket(zmq.SUB)  # what the graph takes in (an [[external]] publisher's messages)
        curve_server(sub_in, gpub, gsec)
        sub_in.subscribe(b"")
        sub_in.bind(f"tcp://127.0.0.1:{in_port}")
        socks += [xpub, sub_in]

        def client(kind, name):
            s = client_ctx.socket(kind)
            if name != "plain":
                curve_client(s, *pairs[name], gpub)
            s.connect(f"tcp://127.0.0.1:{out_port if kind == zmq.SUB else in_port}")
            if kind == zmq.SUB:
                s.subscribe(b"")
            socks.append(s)
            return s

        readers = {n: client(zmq.SUB, n) for n in ("peer", "stranger", "plain")}
        writers = {n: client(zmq.PUB, n) for n in ("peer", "stranger", "plain")}
        got = {n: 0 for n in readers}
        injected = []
        for _ in range(300):  # bounded: the admitted peer's handshake completes long before
            xpub.send_multipart([b"joint_state\0", b"x"])
            for n, w in writers.items():
                w.send_multipart([b"cmd\0", n.encode()])
            for n, r in readers.items():
                while r.poll(0):
                    r.recv_multipart()
                    got[n] += 1
            while sub_in.poll(10):
                injected.append(sub_in.recv_multipart()[1].decode())
            if got["peer"] >= 20 and injected.count("peer") >= 20:
                break
        assert got["peer"] >= 20 and injected.count("peer") >= 20
        assert got["stranger"] == 0 and got["plain"] == 0  # no handshake: nothing received
        assert set(injected) == {"peer"}  # and nothing injected
    finally:
        for s in socks:
            s.close(linger=0)
        auth.stop()
        server_ctx.term()
        client_ctx.term()
