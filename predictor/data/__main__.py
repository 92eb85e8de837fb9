"""``python -m predictor.data`` / ``sharedspace-data``: summarise a recording, optionally plot it."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sharedspace-data",
        description="Summarise a shared-space recording (HBS by default): agents per class, duration, dt, "
        "extent, speed percentiles and prediction windows per split.",
    )
    p.add_argument("--csv", metavar="PATH", help="a CSV in the sharedspace schema instead of HBS")
    p.add_argument("--scene", metavar="ID", help="scene_id to use when the CSV holds several")
    p.add_argument("--data", metavar="PATH", help="HBS file or directory holding hbs.csv (else SHAREDSPACE_DATA, the cache, or a download)")
    p.add_argument("--no-download", action="store_true", help="never download HBS")
    p.add_argument("--obs-len", type=int, default=6, help="observed frames per window (default 6 = 3 s at 2 Hz)")
    p.add_argument("--pred-len", type=int, default=6, help="predicted frames per window (default 6)")
    p.add_argument("--plot", metavar="OUT.png", help="draw every trajectory coloured by class, the test period marked")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from . import WindowConfig, load_csv, load_hbs
    from .errors import USER_ERRORS
    from .summary import plot_recording, summarize

    try:
        rec = load_csv(args.csv, scene_id=args.scene) if args.csv else load_hbs(args.data, download=not args.no_download)
        cfg = WindowConfig(obs_len=args.obs_len, pred_len=args.pred_len)
    except (*USER_ERRORS, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(summarize(rec, cfg).format())
    if args.plot:
        plot_recording(rec, args.plot, cfg)
        print(f"plot        {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
