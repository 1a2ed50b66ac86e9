"""``assistant replay WALK``: run a recorded or simulated walk through exactly the same runtime
as the live camera (threads, latest-frame-wins, speech, faults), then print per-stage timings.

``--realtime`` (default) delivers frames at their recorded pace, as a camera would, so frames the
machine cannot keep up with are dropped and latency is measured as it would be live;
``--fast`` delivers them as fast as the pipeline takes them (nothing dropped).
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
from assistant.sensing.sources import WalkSource


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("walk", metavar="WALK", help="walk directory (recorded or simulated)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="fast", action="store_false",
                      help="deliver frames at the recorded pace, dropping what cannot be "
                      "processed in time (default)")
    pace.add_argument("--fast", dest="fast", action="store_true",
                      help="deliver frames as fast as the pipeline takes them, none dropped")
    p.set_defaults(fast=False)
    p.add_argument("--speed", type=float, default=1.0, help="realtime speed factor (default 1)")
    p.add_argument("--loop", type=int, default=1, help="play the walk N times (default 1)")
    add_common_args(p, profile_default=None, voice_default="off")
    p.add_argument("--record", metavar="OUT", default=None,
                   help="record what the runtime received into a new walk OUT")
    p.add_argument("--record-streams", default="depth,left", metavar="LIST",
                   help="streams to record (default depth,left)")


def run(args: argparse.Namespace) -> int:
    streams: tuple[str, ...] | str = args.stereo
    if args.record:
        from assistant.sensing.walk import WalkReader

        avail = tuple(WalkReader(args.walk).meta.streams)
        rec = parse_streams(args.record_streams)
        streams = tuple(x for x in avail
                        if x in WalkSource.streams_for(args.stereo, avail) or x in rec)
    src = WalkSource(args.walk, realtime=not args.fast, loop=args.loop, speed=args.speed,
                     streams=streams)
    settings = settings_from_args(args, rig=args.profile or src.rig)
    print(f"replay {args.walk}: {len(src.reader)} frames, rig {src.rig.name!r}, "
          f"{'fast' if args.fast else f'realtime x{args.speed:g}'}"
          + (f"; {src.reader.report.summary()}" if src.reader.report.n_skipped
             or src.reader.report.truncated_tail else ""))
    sink = make_sink(args.speech, settings)
    app = App(settings, src, sink, stereo=args.stereo, stereo_method=args.stereo_method,
              record_to=args.record, record_streams=parse_streams(args.record_streams),
              commands=make_commands(args, settings, sink),
              visualize=make_viewer(args, settings.rig.camera))
    report = run_app(app, args)
    return 0 if report.frames_processed > 0 else 1
