"""The live web dashboard (``foveate dashboard``): a server in its own process and a static
page, showing one daemon — the camera's view with overlays, plots, state, faults, events —
and sending its commands through the daemon's command channel."""
