"""A node process that ends on its own and is sent the launcher's SIGINT while its last messages are still
being delivered (the runner's final ``Context.destroy``, up to LINGER) exits cleanly: no KeyboardInterrupt
traceback, exit code 0. A real runner process; the node module is written for the test."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.process

NODE = '''
import os, signal, threading, time

import zmq

from passive_haptics.graph.node import Node


class Stopper(Node):
    description = "ends on its own with a message queued toward a peer that never comes"

    def setup(self):
        self.out = zmq.Context.instance().socket(zmq.PUSH)
        self.out.setsockopt(zmq.LINGER, 1500)  # the destroy below waits this long for the peer
        self.out.connect("tcp://127.0.0.1:9")  # discard port: nothing listens, the message stays queued
        self.out.send(b"last words")
        self.add_timer(0.01, self.request_stop, gated=False)

    def teardown(self):
        def interrupt():  # the launcher's stop, arriving while the process delivers what it queued
            time.sleep(0.3)
            os.kill(os.getpid(), signal.SIGINT)
        threading.Thread(target=interrupt, daemon=True).start()
        print("teardown", flush=True)


NODE = Stopper
'''


def test_a_sigint_while_the_last_messages_go_out_is_no_traceback(tmp_path):
    pkg = tmp_path / "signal_nodes"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "stopper.py").write_text(textwrap.dedent(NODE))
    config = tmp_path / "stopper.json"
    config.write_text(json.dumps({"name": "stopper", "module": "signal_nodes.stopper", "run_dir": str(tmp_path)}))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))}
    proc = subprocess.run([sys.executable, "-m", "passive_haptics.graph.runner", str(config)], env=env,
                          capture_output=True, text=True, timeout=60)
    assert "teardown" in proc.stdout, proc.stderr
    assert "KeyboardInterrupt" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stderr
