"""Inputs for FrankMocap on only the frames labels reads.

The clip stage lists, per video, the 1-based EPIC frames the labels stage will read
(``clips/hand_frames/<video_id>.txt``: each clip's T sampled frames and ``hand_margin``
frames either side). This tool makes one folder of images per video,
``<out>/<video_id>/frame_%010d.jpg``, from the source each clip was cut from (the
index's ``source`` column): links to EPIC's extracted ``rgb_frames`` JPEGs, or frames
decoded (frame-accurately) from the MP4 or the tar. FrankMocap's hand demo takes such
a folder as ``--input_path`` and names its pickles ``frame_%010d_prediction_result.pkl``
(the ``epic`` naming), which labels maps back to EPIC frames.

    python -m palmcast.data.hand_frames CLIPS_DIR EPIC_ROOT OUT_DIR

Frames already in ``OUT_DIR`` are kept, so a stopped run resumes. Bad input is one line
naming the file, and exit status 1.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import cv2

from palmcast.data.clips import HAND_FRAMES_DIR, ClipError, read_table
from palmcast.data.frankmocap_names import image_name
from palmcast.data.video import FolderFramesReader, VideoError, open_reader

CHUNK = 16


def _frames(path: Path) -> list[int]:
    try:
        return [int(n) for n in path.read_text().split()]
    except ValueError:
        raise ClipError(f"{path}: expected one integer frame number per line") from None


def prepare(clips_dir: Path, epic_root: Path, out_dir: Path, backend: str = "av") -> dict[str, int]:
    """Write (or link) every listed frame; returns {video_id: frames now in its folder}."""
    clips_dir, epic_root, out_dir = Path(clips_dir), Path(epic_root), Path(out_dir)
    sources = {r["video_id"]: r["source"] for r in read_table(clips_dir / "index.csv", ("video_id", "source"))}
    lists = sorted((clips_dir / HAND_FRAMES_DIR).glob("*.txt"))
    if not lists:
        raise ClipError(f"{clips_dir / HAND_FRAMES_DIR}: no <video_id>.txt lists (is this the clip stage's output?)")
    done: dict[str, int] = {}
    for lst in lists:
        vid = lst.stem
        if vid not in sources:
            raise ClipError(f"{lst}: video {vid} has no clip in {clips_dir / 'index.csv'}")
        src = epic_root / sources[vid]
        folder = out_dir / vid
        folder.mkdir(parents=True, exist_ok=True)
        todo = [n for n in _frames(lst) if not (folder / image_name(n, "epic")).exists()]
        if todo:
            reader = open_reader(src, backend)
            try:
                if isinstance(reader, FolderFramesReader):  # extracted rgb_frames: link, do not copy
                    for n in todo:
                        target = (src / image_name(n, "epic")).resolve()
                        if not target.is_file():
                            raise VideoError(f"{target}: frame {n} is missing")
                        os.symlink(target, folder / image_name(n, "epic"))
                else:
                    for i in range(0, len(todo), CHUNK):  # a few full-HD frames in memory at a time
                        part = todo[i : i + CHUNK]
                        for n, rgb in zip(part, reader.read(part), strict=True):
                            cv2.imwrite(str(folder / image_name(n, "epic")), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                        [cv2.IMWRITE_JPEG_QUALITY, 95])
            finally:
                reader.close()
        done[vid] = len(list(folder.glob("frame_*.jpg")))
    return done


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m palmcast.data.hand_frames", description=__doc__.split("\n\n")[0])
    p.add_argument("clips_dir", type=Path, help="the clip stage's output (palmcast show clip --path)/clips")
    p.add_argument("epic_root", type=Path, help="the EPIC-KITCHENS download (the clip stage's input `epic`)")
    p.add_argument("out_dir", type=Path, help="where to write <video_id>/frame_%%010d.jpg")
    p.add_argument("--backend", default="av", choices=["av", "cv2"])
    args = p.parse_args(argv)
    try:
        done = prepare(args.clips_dir, args.epic_root, args.out_dir, args.backend)
    except (ClipError, VideoError, OSError) as e:
        print(f"hand_frames: {e}", file=sys.stderr)
        return 1
    print(f"hand_frames: {sum(done.values())} frames of {len(done)} videos under {args.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
