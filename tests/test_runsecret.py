"""The run's secret through an inherited pipe (graph/runsecret.py): a child reads it once and closes the
descriptor, its environment names only the descriptor's number; a stale number is never waited on."""

import os
import subprocess
import sys

from passive_haptics.graph.runsecret import RUN_SECRET_ENV, RUN_SECRET_FD_ENV, child_env, given_secret, secret_pipe

CHILD = """
import os, sys
from passive_haptics.graph.runsecret import RUN_SECRET_FD_ENV, given_secret
fd = int(os.environ[RUN_SECRET_FD_ENV])
secret = given_secret()
try:
    os.fstat(fd)
    closed = False
except OSError:
    closed = True
environ = open("/proc/self/environ", "rb").read()
print(secret, closed, secret.encode() in environ, given_secret() == secret)
"""


def test_a_child_reads_the_secret_from_its_pipe_closes_it_and_has_it_in_no_environment():
    secret = "s3cret-" + os.urandom(8).hex()
    fd = secret_pipe(secret)
    try:
        env = child_env({**os.environ, RUN_SECRET_ENV: "not-this-one"}, fd)
        assert RUN_SECRET_ENV not in env and env[RUN_SECRET_FD_ENV] == str(fd)
        out = subprocess.run([sys.executable, "-c", CHILD], env=env, pass_fds=(fd,), capture_output=True, text=True,
                             timeout=60)
    finally:
        os.close(fd)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [secret, "True", "False", "True"]  # read, closed, not in its environ, kept


def test_without_a_pipe_the_environment_variable_is_read():
    assert given_secret({RUN_SECRET_ENV: "by-hand"}) == "by-hand"
    assert given_secret({}) == ""


def test_a_stale_descriptor_number_is_not_waited_on_nor_closed():
    r, w = os.pipe()  # a pipe of something else, still open for writing: its read would block
    try:
        assert given_secret({RUN_SECRET_FD_ENV: str(r)}) == ""
        os.fstat(r)  # left open
        assert os.get_blocking(r)  # and as it was
        f = os.open(os.devnull, os.O_RDONLY)
        try:
            assert given_secret({RUN_SECRET_FD_ENV: str(f)}) == ""  # not a pipe
        finally:
            os.close(f)
        assert given_secret({RUN_SECRET_FD_ENV: "999999"}) == "" and given_secret({RUN_SECRET_FD_ENV: "x"}) == ""
    finally:
        os.close(r)
        os.close(w)
