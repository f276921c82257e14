"""Open a flight's recording (``DIR/flight.rrd``) in rerun's viewer: ``tubefly replay DIR``.

The viewer is the ``rerun`` program shipped inside the ``rerun-sdk`` wheel (package
``rerun_cli``), run directly, so that it is found in a virtual environment that is not on
``PATH`` and so that Ctrl-C or a signal reaches the viewer itself (``python -m rerun``
would run it as a child process). Two ways:

- native (default): a desktop window; it needs a display (``DISPLAY`` or
  ``WAYLAND_DISPLAY`` on Linux). Without one, :func:`replay` says what to do instead and
  returns 2: copy the file to a machine with a display and run ``rerun flight.rrd``
  there, or use ``--web``.
- ``--web``: rerun serves its web viewer over HTTP (port 9090 by default) and the
  recording over gRPC (port 9876); open :func:`web_viewer_url` in a browser, on this machine
  or through an SSH tunnel (``ssh -L 9090:localhost:9090 -L 9876:localhost:9876 HOST``);
  both servers listen on 127.0.0.1 only.

The viewer runs in the foreground until it is closed (Ctrl-C for ``--web``).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = [
    "RECORDING_NAME",
    "find_recording",
    "has_display",
    "replay",
    "rerun_executable",
    "viewer_command",
    "web_viewer_url",
]

RECORDING_NAME = "flight.rrd"
"""File name of a flight's recording inside its output folder."""


def find_recording(directory: str | Path) -> Path | None:
    """``directory/flight.rrd``, or ``directory`` itself if it is an ``.rrd`` file; else None."""
    path = Path(directory)
    if path.is_file() and path.suffix == ".rrd":
        return path
    candidate = path / RECORDING_NAME
    return candidate if candidate.is_file() else None


def has_display(environ: dict[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a native window can open.

    Always on macOS and Windows; on Linux and other Unix systems when ``DISPLAY`` or
    ``WAYLAND_DISPLAY`` is set (non-empty).
    """
    environ = dict(os.environ) if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str | None:
    """Path of rerun's viewer program, or None if there is none.

    ``RERUN_CLI_PATH`` if set, else the one shipped in the ``rerun-sdk`` wheel
    (``rerun_cli/rerun``), else ``rerun`` on ``PATH``.
    """
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    suffix = ".exe" if sys.platform.startswith("win") else ""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        folder = Path(spec.origin).parent
        candidates = [folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun", folder / "rerun"]
        for candidate in candidates:
            exe = candidate.with_name(candidate.name + suffix)
            if exe.is_file():
                return str(exe)
    return shutil.which("rerun")


def web_viewer_url(web_port: int = 9090, grpc_port: int = 9876) -> str:
    """The address to open in a browser for ``--web`` (the viewer and its data source)."""
    return f"http://localhost:{web_port}/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{grpc_port}%2Fproxy"


def viewer_command(
    executable: str, recording: Path, web: bool, web_port: int = 9090, grpc_port: int = 9876
) -> list[str]:
    """The command that opens ``recording`` in rerun's viewer (native, or web on localhost)."""
    cmd = [executable]
    if web:
        cmd += [
            "--web-viewer",
            "--web-viewer-port",
            str(web_port),
            "--port",
            str(grpc_port),
            "--bind",
            "127.0.0.1",
        ]
    return [*cmd, str(recording)]


def replay(
    directory: str | Path,
    web: bool = False,
    *,
    web_port: int = 9090,
    grpc_port: int = 9876,
    echo: Callable[[str], None] | None = None,
    run: Callable[[Sequence[str]], int] | None = None,
    environ: dict[str, str] | None = None,
) -> int:
    """Open ``directory/flight.rrd`` in rerun's viewer; return an exit code.

    Args:
        directory: a flight's output folder (``tubefly fly ... --out DIR``) or an ``.rrd``.
        web: serve the web viewer instead of opening a native window.
        web_port: HTTP port of the web viewer (``--web``).
        grpc_port: gRPC port the web viewer reads the recording from (``--web``).
        echo: where the one-line messages go (default: stderr).
        run: runs the viewer command and returns its exit code (default: subprocess, in
            the foreground); tests pass a stand-in.
        environ: the environment to look for a display in (default ``os.environ``).

    Returns:
        0 (or the viewer's own exit code) after the viewer closed; 2 when there is no
        recording in ``directory`` or no display for the native viewer, 1 when rerun's
        viewer is not installed (one line says why and what to do).
    """
    if echo is None:

        def echo(msg: str) -> None:
            print(msg, file=sys.stderr)

    recording = find_recording(directory)
    if recording is None:
        echo(
            f"replay: no {RECORDING_NAME} in {directory} "
            f"(write one with: tubefly fly SCENARIO --out {directory})"
        )
        return 2
    if not web and not has_display(environ):
        echo(
            f"replay: no display (DISPLAY / WAYLAND_DISPLAY unset): run "
            f"`rerun {recording}` on a machine with a display, or "
            f"`tubefly replay {directory} --web` and open http://localhost:{web_port}"
        )
        return 2
    executable = rerun_executable()
    if executable is None:
        echo("replay: rerun's viewer is not installed: pip install rerun-sdk")
        return 1
    cmd = viewer_command(executable, recording, web, web_port, grpc_port)
    if web:
        echo(
            f"replay: serving rerun's web viewer on localhost: open "
            f"{web_viewer_url(web_port, grpc_port)} (Ctrl-C stops)"
        )
    if run is None:

        def run(command: Sequence[str]) -> int:
            try:
                return subprocess.run(list(command), check=False).returncode
            except KeyboardInterrupt:
                return 0

    return int(run(cmd))
