"""The processes of a real-time run and the keys each one holds.

One owner for both, so that `delaylab up` and the compose demo (``python -m delaylab.realtime keys``) give
every process the same least privilege: the derived keys of what its role signs and checks
(:data:`delaylab.runtime.auth.ROLE_KEYS`), never the run's master key.
"""

from __future__ import annotations

import os
from pathlib import Path

from delaylab.edges.transport import key_expressions
from delaylab.runtime import auth


def participants(sc) -> list[tuple[str, str | None]]:
    """``(role, robot id)`` of every process of a run: one robot process per robot, then the shim and the cloud.

    The id is None for a scenario without a fleet (the processes then need no ``--robot``).
    """
    if not sc.fleet:
        return [("robot", None), ("shim", None), ("cloud", None)]
    return [("robot", r.id) for r in sc.fleet] + [("shim", None), ("cloud", None)]


def process_name(role: str, robot_id: str | None) -> str:
    """``robot``, ``shim``, ``cloud``, or ``robot:ID`` for one robot of a fleet."""
    return role if robot_id is None else f"{role}:{robot_id}"


def file_name(name: str) -> str:
    """A :func:`process_name` as a file or folder name (``robot-ID`` for ``robot:ID``)."""
    return name.replace(":", "-")


def role_keyrings(sc, master: auth.Keyring) -> dict[str, auth.Keyring]:
    """Each process's keyring (by :func:`process_name`): a fleet's robot holds its own robot's keys, the shim
    and the cloud those of every robot they serve."""
    every = [r.id for r in sc.fleet] or [sc.robot.id]
    return {process_name(role, rid): auth.role_keyring(master, role, [key_expressions(r) for r in
                                                                       ([rid] if rid else every)])
            for role, rid in participants(sc)}


def write_role_keys(sc, out: Path) -> dict[str, Path]:
    """A fresh run's keyrings, each in a folder of its own (``OUT/robot/run.key``, ``OUT/robot-ID/run.key``,
    ``OUT/shim/run.key``, ``OUT/cloud/run.key``), so that each can be a volume that only its process mounts.
    The master key is written nowhere."""
    written = {}
    for name, keyring in role_keyrings(sc, auth.Keyring(auth.new_run_id(), auth.new_key())).items():
        folder = Path(out) / file_name(name)
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(folder, 0o700)  # a volume's mount point may come with another mode
        written[name] = auth.write_keyring(folder / "run.key", keyring)
    return written
