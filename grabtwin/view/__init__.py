"""``grabtwin view``: a live browser view of the twin beside the machine.

    import grabtwin.view
    grabtwin.view.serve("udp://127.0.0.1:9871", datasheet="machine.toml")   # what `grabtwin live --publish` sends to
    grabtwin.view.serve("out/live", datasheet="machine.toml")               # a recording directory: slider, play
    grabtwin.view.serve("run-07.csv", datasheet="machine.toml")             # a machine log, replayed here

Modules, one job each: source (the three SOURCE kinds as one kind of
frame), scene (the URDF's 3D scene), panels (readout, health, traces,
spectrum, top view), spectrum (the last window's spectrum), server (the viser
server and what moves it), browser (the headless chromium the tests drive),
command (the CLI). Rendering happens in the browser and in the view's own
process; the twin only publishes.
"""

from __future__ import annotations

__all__ = ["ViewOptions", "serve"]


def __getattr__(name: str):
    if name in __all__:
        from grabtwin.view import server

        return getattr(server, name)
    raise AttributeError(f"module 'grabtwin.view' has no attribute {name!r}")
