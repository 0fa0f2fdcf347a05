"""Frame-accurate seeking on every container/codec accepted, and safe rgb_frames tars."""

from __future__ import annotations

import io
import tarfile
from pathlib import Path

import av
import numpy as np
import pytest

from palmcast.data.video import (
    AvVideoReader,
    Cv2VideoReader,
    FolderFramesReader,
    TarFramesReader,
    VideoError,
    open_reader,
)
from tests.fixtures_epic import decode_index, write_rgb_frames, write_video

# (codec, fps, gop, bframes): x264 with a long GOP and B-frames is the hard case.
CASES = [("libx264", 59.94, 250, 3), ("libx264", 10.0, 12, 0), ("mpeg4", 50.0, 30, 2), ("mp4v", 29.97, 12, 0)]
WANTED = [1, 2, 97, 150, 149, 37, 38, 58, 200, 199]


@pytest.fixture(scope="module")
def videos(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, list[np.ndarray]]]:
    root = tmp_path_factory.mktemp("videos")
    out = {}
    for codec, fps, gop, bf in CASES:
        path = root / f"{codec}_{fps}.MP4"
        write_video(path, 200, fps, codec, gop=gop, bframes=bf)
        with av.open(str(path)) as c:
            seq = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
        out[f"{codec}@{fps}"] = (path, seq)
    return out


@pytest.mark.parametrize("case", [f"{c}@{f}" for c, f, _, _ in CASES])
@pytest.mark.parametrize("backend", ["av", "cv2"])
def test_seeking_is_frame_accurate(videos: dict, case: str, backend: str) -> None:
    path, seq = videos[case]
    assert [decode_index(f) for f in seq] == list(range(200))  # the fixture itself is sound
    with open_reader(path, backend) as reader:
        assert reader.num_frames == 200
        got = reader.read(WANTED)
    for n, img in zip(WANTED, got, strict=True):
        assert decode_index(img) == n - 1, f"{case}/{backend}: frame {n}"
        assert np.array_equal(img, seq[n - 1]), f"{case}/{backend}: frame {n} differs from sequential decode"


def test_readers_agree_and_reject_outside_frames(videos: dict) -> None:
    path, _ = videos["libx264@59.94"]
    with AvVideoReader(path) as a, Cv2VideoReader(path) as c:
        for n in (5, 120, 60):
            assert np.array_equal(a.read([n])[0], c.read([n])[0])
        with pytest.raises(VideoError, match=r"frame 201 is outside the video \(frames 1\.\.200\)"):
            a.read([201])
        with pytest.raises(VideoError, match="frame 0 is outside"):
            c.read([0])


def test_unreadable_video_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "P01_01.MP4"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(VideoError, match=r"P01_01\.MP4: cannot open video"):
        AvVideoReader(bad)


@pytest.mark.parametrize("as_tar", [True, False])
def test_rgb_frames_tar_and_folder(tmp_path: Path, as_tar: bool) -> None:
    target = tmp_path / ("P01_01.tar" if as_tar else "P01_01")
    frames = write_rgb_frames(target, 30, as_tar)
    reader = open_reader(target)
    assert isinstance(reader, TarFramesReader if as_tar else FolderFramesReader)
    assert reader.num_frames == 30
    got = reader.read([30, 1, 15])
    assert [decode_index(g) for g in got] == [29, 0, 14]
    assert np.abs(got[0].astype(int) - frames[29]).mean() < 3  # JPEG, close to the source
    reader.close()


@pytest.mark.parametrize("name", ["../escape.jpg", "/etc/frame_0000000001.jpg", "a/../../frame_0000000002.jpg"])
def test_tar_with_unsafe_member_is_refused_and_nothing_written(tmp_path: Path, name: str) -> None:
    target = tmp_path / "rgb" / "P01_01.tar"
    write_rgb_frames(target, 3, True, extra_members={name: b"x"})
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(VideoError, match=r"P01_01\.tar: member .* has an absolute path or '\.\.'; archive refused"):
        TarFramesReader(target)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    assert not Path("/etc/frame_0000000001.jpg").exists()


def test_tar_link_member_refused(tmp_path: Path) -> None:
    target = tmp_path / "P01_01.tar"
    with tarfile.open(target, "w") as tar:
        info = tarfile.TarInfo("frame_0000000001.jpg")
        info.type, info.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(info, io.BytesIO(b""))
    with pytest.raises(VideoError, match="is a link; archive refused"):
        TarFramesReader(target)


def test_tar_missing_frame_and_truncated_tar(tmp_path: Path) -> None:
    target = tmp_path / "P01_01.tar"
    write_rgb_frames(target, 5, True)
    with TarFramesReader(target) as r:
        with pytest.raises(VideoError, match="frame 6 is outside"):
            r.read([6])
    data = target.read_bytes()
    (tmp_path / "cut.tar").write_bytes(data[: len(data) // 3])
    with pytest.raises(VideoError, match=r"cut\.tar"):
        with TarFramesReader(tmp_path / "cut.tar") as r:
            r.read(list(range(1, 6)))
