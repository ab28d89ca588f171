"""PROTOCOL_VERSION (id 300), packed by pymavlink although no bundled dialect has it.

QGC's older connect sequence asks for it (``MAV_CMD_REQUEST_PROTOCOL_VERSION`` 519, or
``REQUEST_MESSAGE`` 300) to agree on MAVLink 2 (``docs/mavlink-vehicle.md#connect-sequence``).
The message lives in MAVLink's minimal set, but pymavlink 2.4.50's ``common``, ``minimal``,
``standard`` and ``all`` dialects lack it. Rather than pack bytes by hand, the bridge gives
pymavlink's own generator (``pymavlink.generator.mavgen``) the one-message definition in
``bridge/protocol_version.xml`` and loads the module it writes: its message class packs
through any MAVLink 2 encoder of the ``common`` dialect (sequence, ids, signing), since packing
needs only the message's own layout and CRC extra. The module is built once per process, in a
temporary directory, in well under a second.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io
import tempfile
from pathlib import Path
from types import ModuleType

from bridge.mavlink_dialect import mavlink

__all__ = ["PROTOCOL_VERSION_ID", "dialect", "protocol_version"]

PROTOCOL_VERSION_ID = 300
XML = Path(__file__).with_name("protocol_version.xml")
MAVLINK2 = 200  # the only version the bridge speaks (QGC master drops MAVLink 1)


@functools.cache
def dialect() -> ModuleType:
    """The pymavlink dialect module generated from ``protocol_version.xml``."""
    from pymavlink.generator import mavgen

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "skylamp_protocol_version"
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=False)
        with contextlib.redirect_stdout(io.StringIO()):  # mavgen narrates on stdout
            ok = mavgen.mavgen(opts, [str(XML)])
        path = out.with_suffix(".py")
        spec = importlib.util.spec_from_file_location("skylamp_protocol_version", path)
        if not ok or spec is None or spec.loader is None:
            raise RuntimeError("pymavlink's generator could not build PROTOCOL_VERSION")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return module


def protocol_version() -> mavlink.MAVLink_message:
    """This vehicle's PROTOCOL_VERSION: MAVLink 2 only; the git hashes are not known (0)."""
    message: mavlink.MAVLink_message = dialect().MAVLink_protocol_version_message(
        MAVLINK2, MAVLINK2, MAVLINK2, [0] * 8, [0] * 8
    )
    return message
