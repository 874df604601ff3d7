"""What an animation can be asked for: vertical direction and file formats. A module of its
own so that the command line offers them without importing matplotlib and CasADi."""

from __future__ import annotations

#: World axes in order.
WORLD_AXES = "xyz"
#: Directions ``up`` may name: a world axis, or its negative.
UP_CHOICES = tuple(WORLD_AXES) + tuple("-" + a for a in WORLD_AXES)
#: Animation file formats, by suffix: GIF (pillow), MP4 (ffmpeg).
FORMATS = (".gif", ".mp4")
