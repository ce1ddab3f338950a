"""``berth view TRAJ.csv... | RUN_DIR [--html FILE.html | --serve [--host H] [--port P] | --video FILE.mp4|.gif] [--speed F]``."""

from __future__ import annotations

import argparse

from fmu.parsing import float_flag, int_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    sub = subparsers.add_parser(
        "view",
        help="play trajectories in 3D (meshcat): offline HTML file or a local server",
        description="Play trajectories (CSV + JSON sidecar) or a run directory's eval/ trajectories in a meshcat "
        "scene: top-down camera, berth zone, ships animated at 1 step = 1 s times --speed.",
    )
    sub.add_argument("inputs", nargs="+", metavar="TRAJ.csv|RUN_DIR", help="trajectory files and/or run directories")
    mode = sub.add_mutually_exclusive_group(required=True)
    mode.add_argument("--html", metavar="FILE.html", help="write one self-contained HTML file (.html or .htm) that works offline")
    mode.add_argument("--serve", action="store_true", help="serve the scene with meshcat on --host (default localhost only) until Ctrl-C")
    mode.add_argument("--video", metavar="FILE", help="write a video (.mp4: the video extra; .gif: Pillow) of the top view, "
                      "one frame per step, --speed frames per second")
    sub.add_argument("--speed", type=float_flag, default=1.0,
                     help="playback speed factor, 1e-6 to 1e6 (default 1: one 1 s step per second)")
    sub.add_argument("--host", default="127.0.0.1",
                     help="the one address --serve listens on: an IP address of this machine or localhost (default 127.0.0.1)")
    sub.add_argument("--port", type=int_flag, default=7000, help="port --serve listens on, 1 to 65535 (default 7000)")
    sub.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from visualization.playback import export_html, serve

    if args.serve:
        return serve(args.inputs, host=args.host, port=args.port, speed=args.speed)
    if args.video:
        from visualization.video import write_video

        print(write_video(args.inputs, args.video, speed=args.speed))
        return 0
    print(export_html(args.inputs, args.html, speed=args.speed))
    return 0
