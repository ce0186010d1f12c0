"""python -m dfgat.weights export --backbone CKPT --matcher CKPT --out FILE: bundle two checkpoints;
python -m dfgat.weights show [FILE]: print a bundle's settings and metadata."""

from __future__ import annotations

import argparse
import json
import sys

from dfgat.checkpoints import CheckpointError
from dfgat.weights import DEFAULT_WEIGHTS, export_weights, load_weights


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dfgat.weights")
    commands = parser.add_subparsers(dest="command", required=True)
    export = commands.add_parser("export", help="bundle a backbone and a matcher checkpoint")
    export.add_argument(
        "--backbone", required=True, help="BackboneModule checkpoint or backbone weights file"
    )
    export.add_argument("--matcher", required=True, help="MatcherModule checkpoint (dfgat-train)")
    export.add_argument("--out", default=str(DEFAULT_WEIGHTS))
    export.add_argument("--data", default=None, help="the dataset both were trained on (recorded)")
    export.add_argument("--commands", default=None, help="how they were trained (recorded)")
    export.add_argument(
        "--keypoint-radius",
        type=float,
        default=None,
        help="non-maximum suppression radius of the keypoints the matcher was trained on "
        "(dfgat-extract settings.keypoint_radius; default 0.9 m, 3 voxels of 0.3 m)",
    )
    show = commands.add_parser("show", help="print a bundle's settings and metadata")
    show.add_argument("path", nargs="?", default=str(DEFAULT_WEIGHTS))
    args = parser.parse_args(argv)
    try:
        if args.command == "export":
            metadata = {
                key: value for key, value in (("data", args.data), ("commands", args.commands)) if value
            }
            inference = {} if args.keypoint_radius is None else {"keypoint_radius": args.keypoint_radius}
            path = export_weights(
                args.backbone, args.matcher, args.out, inference=inference, metadata=metadata
            )
            said = f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB)"
        else:
            weights = load_weights(args.path)
            said = json.dumps({"inference": weights.inference, "metadata": weights.metadata}, indent=2)
    except (CheckpointError, OSError) as error:
        # a refused or unreadable file, or an unwritable --out: one line naming it, as every dfgat command
        parser.exit(2, f"{parser.prog}: error: {' '.join(str(error).split())}\n")
    print(said)
    return 0


if __name__ == "__main__":
    sys.exit(main())
