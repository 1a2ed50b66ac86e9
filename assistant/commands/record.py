"""``assistant record OUT``: record a walk from the OAK-D in the project's walk format, while
assisting (default) or alone (``--no-assist``).

Recording never blocks capture: frames go to the writer through a bounded queue, and when the
disk cannot keep up the frames that do not fit are dropped and counted in the walk's metadata
(``dropped_frames``). A full disk stops the recording (said aloud) and assistance continues.
Ctrl-C or "stop" closes the walk within 2 s; a walk cut off harder (power loss) still replays up
to its last complete frame.
"""

from __future__ import annotations

import argparse

from assistant.app import App
from assistant.commands.run import (
    add_common_args,
    make_commands,
    make_sink,
    make_viewer,
    parse_streams,
    run_app,
    settings_from_args,
)


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("out", metavar="OUT", help="walk directory to create")
    add_common_args(p, profile_default="oakd-helmet")
    p.add_argument("--streams", default="depth,left,right,rgb", metavar="LIST",
                   help="streams to record: depth,disparity,left,right,rgb "
                   "(default depth,left,right,rgb; the IMU is always recorded)")
    p.add_argument("--no-assist", action="store_true",
                   help="record only: no detection and no announcements")
    p.add_argument("--overwrite", action="store_true", help="replace an existing walk at OUT")


def run(args: argparse.Namespace) -> int:
    from assistant.sensing.sources import OakdSource

    settings = settings_from_args(args)
    streams = parse_streams(args.streams)
    src = OakdSource(settings.rig, backoff_s=settings.thresholds.runtime.reconnect_backoff_s,
                     right="right" in streams, rgb="rgb" in streams)
    sink = make_sink(args.speech, settings)
    app = App(settings, src, sink, stereo=args.stereo, stereo_method=args.stereo_method,
              record_to=args.out,
              record_streams=streams, record_overwrite=args.overwrite,
              commands=make_commands(args, settings, sink), assist=not args.no_assist,
              visualize=None if args.no_assist else make_viewer(args, settings.rig.camera),
              settings_from_source=True)
    report = run_app(app, args)
    return 0 if report.record_frames > 0 else 1
