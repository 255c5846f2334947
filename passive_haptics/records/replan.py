"""Re-planning a recorded run: the experiment's settings come from the recording itself.

A log holds the manifest its graph started with (the ``graph.json`` attachment:
every node's module and typed parameters, the graph's clock). A re-plan launch
file (``launch/replan.toml``) names the nodes to run again on the recorded
states (wall, planner, brake) and only the parameters that change (the
planner's strategy...); :func:`apply_recording` gives each of its nodes that
the recording also ran (same name and module) the recorded parameters, with
the launch file's own on top (a recorder keeps the launch file's), and the graph
the recorded sample rate. So the
walls, the link lengths and the guard's settings are the run's, not copies in
the launch file that could drift from it.
"""

from __future__ import annotations

import glob
import importlib
import json
import os
import re
import tomllib

from passive_haptics.errors import KeyedError
from passive_haptics.graph.node import ParameterError, find_node_class
from passive_haptics.records.mcaplog import LogReader


class ReplanError(KeyedError):
    """A recording that cannot be re-planned (``key``: what is missing or wrong)."""


def recorded_manifest(log_path: str) -> dict:
    """The ``graph.json`` the recording's logger attached."""
    data = LogReader(log_path).attachment("graph.json")
    if data is None:
        raise ReplanError("graph.json", f"{log_path} has no graph.json attachment (not a logger's recording)")
    return json.loads(data)


def _explicit_params(launch_path: str) -> tuple[set, dict]:
    """The global parameter names and, per node name, the parameter names the launch file itself gives. Its
    global ones include those of the files it includes, for any value of their arguments
    (``rendering/${rendering}.toml``: the new planner's rendering is the re-plan's, not the recording's)."""
    with open(launch_path, "rb") as fh:
        data = tomllib.load(fh)
    nodes = {n.get("name"): set(n.get("params", {})) for n in data.get("node", []) if isinstance(n, dict)}
    return set(data.get("params", {})) | _included_globals(launch_path, data, {os.path.abspath(launch_path)}), nodes


def _included_globals(launch_path: str, data: dict, seen: set) -> set:
    """The ``[params]`` names of every file ``data``'s includes may name (``${...}`` read as any text)."""
    names: set = set()
    for inc in data.get("include", []) if isinstance(data.get("include"), list) else ():
        pattern = re.sub(r"\$\{[^}]*\}", "*", str(inc.get("file", "")) if isinstance(inc, dict) else "")
        for path in sorted(glob.glob(os.path.join(os.path.dirname(os.path.abspath(launch_path)), pattern))):
            if os.path.abspath(path) in seen:
                continue
            seen.add(os.path.abspath(path))
            with open(path, "rb") as fh:
                sub = tomllib.load(fh)
            names |= set(sub.get("params", {})) | _included_globals(path, sub, seen)
    return names


def apply_recording(desc, launch_path: str, log_path: str) -> dict:
    """Fill ``desc`` (a loaded re-plan launch) with the recording's settings, in place.

    Returns ``{"nodes": {name: [parameters taken from the recording]}, "rate_hz": rate}``. A
    parameter the launch file gives (in its node table or ``[params]``) is kept; every other one
    of a node the recording ran under the same name and module is the recorded value.
    """
    manifest = recorded_manifest(log_path)
    recorded = {n["name"]: n for n in manifest.get("nodes", [])}
    global_keys, node_keys = _explicit_params(launch_path)
    taken: dict[str, list] = {}
    for spec in desc.nodes:
        old = recorded.get(spec.name)
        if spec.is_exec or old is None or old.get("module") != spec.module:
            continue
        cls = find_node_class(importlib.import_module(spec.module))
        if cls.subscribes_all:
            continue  # a recorder writes the re-plan's own record, as the launch file says
        keep = (node_keys.get(spec.name.rsplit("/", 1)[-1], set()) | global_keys) & set(cls.parameters)
        values = {k: v for k, v in old.get("params", {}).items() if k in cls.parameters and k not in keep}
        try:
            spec.params = cls.validate_params({**values, **{k: spec.params[k] for k in keep}})
        except ParameterError as exc:
            raise ReplanError(f"{spec.name}.{exc.key}", f"recorded parameters of {spec.name}: {exc}") from None
        taken[spec.name] = sorted(values)
    clock = manifest.get("clock") or {}
    rate = clock.get("rate_hz") or next((n["params"]["rate_hz"] for n in recorded.values()
                                          if "rate_hz" in n.get("params", {})), None)
    if rate:
        desc.rate_hz = float(rate)
    return {"nodes": taken, "rate_hz": desc.rate_hz}
