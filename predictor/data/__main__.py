"""``python -m predictor.data`` / ``sharedspace data``: summarise a dataset, optionally plot it."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    from .datasets import add_data_arguments

    p = argparse.ArgumentParser(
        prog="sharedspace-data",
        description="Summarise a shared-space dataset (HBS by default; also dut or a CSV in the sharedspace schema): "
        "scenes, rate, agents per class, extent, speed percentiles, tracking smoothness, and prediction windows, "
        "scenes and target pedestrians per split.",
    )
    add_data_arguments(p)
    p.add_argument("--obs-len", type=int, default=6, help="observed frames per window (default 6 = 3 s at 2 Hz)")
    p.add_argument("--pred-len", type=int, default=6, help="predicted frames per window (default 6)")
    p.add_argument(
        "--per-scene", action="store_true", help="also print one row per scene (split, frames, agents, windows)"
    )
    p.add_argument("--plot", metavar="OUT.png", help="draw every trajectory coloured by class (one panel per scene for "
                   "multi-scene data, the first 12 scenes)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .datasets import dataset_from_args
    from .errors import USER_ERRORS
    from .summary import plot_dataset, summarize
    from .windows import WindowConfig

    try:
        cfg = WindowConfig(obs_len=args.obs_len, pred_len=args.pred_len)
        ds = dataset_from_args(args)
        summary = summarize(ds, cfg)
        text = summary.format() + ("\nscenes\n" + summary.format_per_scene() if args.per_scene else "")
    except (*USER_ERRORS, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text)
    if args.plot:
        plot_dataset(ds, args.plot, cfg)
        print(f"plot        {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
