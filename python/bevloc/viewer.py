"""``bevloc view RUN.rrd [--web [--port N]]``: open a ``bevloc localize --rerun`` recording in the rerun viewer.

The native viewer needs a display (``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux); ``--web`` serves
the web viewer and the recording on this machine's loopback address instead (open the printed URL
in a browser with WebGPU or WebGL 2). Both run the viewer of the installed rerun SDK (``bevloc[viz]``),
which is the version the recording was written with, until it is closed (Ctrl-C for ``--web``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path

from .errors import ConfigError

__all__ = ["add_arguments", "run", "viewer_command"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", metavar="RUN.rrd", help="a recording written by `bevloc localize --rerun RUN.rrd`")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead of opening the native viewer")
    p.add_argument("--port", type=int, default=9090, help="HTTP port of the web viewer (--web; default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="port of the viewer's data server (--web; default 9876)")


def _rerun_executable() -> str:
    try:
        import rerun_cli
    except ImportError as e:
        raise ConfigError(f"the rerun viewer is not installed ({e}): pip install 'bevloc[viz]' (or pip install 'rerun-sdk>=0.46,<0.47')") from e
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
    if not exe.is_file():
        raise ConfigError(f"the rerun viewer binary is missing from the rerun-sdk install ({exe}); reinstall rerun-sdk")
    return str(exe)


def viewer_command(recording: str | Path, web: bool = False, port: int = 9090, grpc_port: int = 9876) -> list[str]:
    """The command line that opens ``recording``; raises ConfigError when it cannot work here."""
    path = Path(recording)
    if not path.is_file():
        raise ConfigError(f"{path}: no such recording (write one with `bevloc localize ... --rerun {path}`)")
    exe = _rerun_executable()
    if web:
        return [exe, "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(port), "--port", str(grpc_port), str(path)]
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ConfigError("the native rerun viewer needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set; "
                          f"use `bevloc view {path} --web` to serve the web viewer on http://127.0.0.1:{port}")
    return [exe, str(path)]


def run(args: argparse.Namespace) -> int:
    cmd = viewer_command(args.recording, web=args.web, port=args.port, grpc_port=args.grpc_port)
    if args.web:
        print(f"serving {args.recording}: open http://127.0.0.1:{args.port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{args.grpc_port}%2Fproxy "
              "(Ctrl-C to stop)", file=sys.stderr)
    # SIGTERM ends this process by SystemExit, and subprocess.call then kills the viewer it started
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    rc = subprocess.call(cmd)
    if rc != 0 and not args.web:
        raise ConfigError(f"the rerun viewer exited with status {rc} (no usable GPU/display? try `bevloc view {args.recording} --web`)")
    return rc
