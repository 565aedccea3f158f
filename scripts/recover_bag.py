#!/usr/bin/env python3
"""Rebuild a complete rosbag2 bag from the .mcap file a killed recorder_node left behind.

  source scripts/env.sh && python scripts/recover_bag.py BAG_DIR [--output OUT_DIR] [--compression zstd|none]

A recorder killed (SIGKILL, power cut of the process, OOM) leaves BAG_DIR/<name>.mcap without its
summary and footer, and no metadata.yaml: neither rosbags nor the mcap readers open it. This reads
the file linearly as far as it is intact (schemas, channels, whole CRC-checked chunks, zstd- or
lz4-compressed or not; the chunk that was being written when the process died is lost) and writes a
new, complete bag to OUT_DIR (default BAG_DIR + "_recovered", its chunks zstd-compressed unless
--compression none) with its metadata.yaml. BAG_DIR itself is left untouched. recorder_node
flushes every flush_period_s (0.5 s by default), so about that much is lost before the kill. Bags
written by rosbags' writer (the recorder's earlier format, 1 MiB chunks) are recovered the same way.

Prints the messages recovered per topic; exit 0. A path that is not a bag (no directory, no .mcap
file in it, not MCAP) or an existing OUT_DIR: one error line, exit 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from apc_controller.bags import COMPRESSIONS, DEFAULT_COMPRESSION, NotABagError, find_mcap, recover_bag


def default_output(bag: Path) -> Path:
    """BAG_DIR + "_recovered" (for a .mcap file path: its directory's)."""
    bag = bag.resolve()
    folder = bag.parent if bag.is_file() else bag
    return folder.with_name(folder.name + "_recovered")


def main(argv: list[str] | None = None) -> int:
    """Recover the bag named on the command line; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", type=Path, help="the bag directory (or its .mcap file)")
    parser.add_argument("--output", type=Path, default=None, help="new bag directory (default: BAG_DIR_recovered)")
    parser.add_argument(
        "--compression",
        choices=sorted(COMPRESSIONS),
        default=DEFAULT_COMPRESSION,
        help=f"chunk compression of the new bag (default {DEFAULT_COMPRESSION})",
    )
    args = parser.parse_args(argv)
    try:
        mcap_file = find_mcap(args.bag)
        output = args.output or default_output(args.bag)
        if output.exists():
            raise FileExistsError(f"{output} already exists; choose another --output")
        scan, counts = recover_bag(args.bag, output, compression=args.compression)
    except (NotABagError, FileExistsError, OSError) as error:
        print(f"recover_bag: error: {error}", file=sys.stderr)
        return 1
    state = (
        "closed cleanly (complete data section)"
        if scan.complete
        else f"cut off: intact up to byte {scan.intact_bytes} of {scan.file_bytes}"
    )
    chunks = ", ".join(c or "uncompressed" for c in sorted(scan.compressions)) or "none"
    print(f"recover_bag: {mcap_file}: {state}; {scan.chunks} intact chunks ({chunks})")
    print(f"recover_bag: wrote {output} with {sum(counts.values())} messages:")
    width = max((len(t) for t in counts), default=5)
    for topic, count in counts.items():
        print(f"  {topic:{width}s} {count:8d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
