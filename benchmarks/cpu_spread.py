"""Which computations change with the CPU, and how much do trial outcomes move? (one machine)

    MUJOCO_GL=egl .venv/bin/python benchmarks/cpu_spread.py [--trials-per-cell 2] [--settings reference,aten=default]

Another CPU runs other SIMD kernels: numpy's dispatched loops (X86_V3 vs X86_V4), OpenBLAS's
DYNAMIC_ARCH kernel (Haswell vs SkylakeX), torch's ATen kernels and MKL (AVX2 vs AVX-512),
oneDNN's JIT (torch's convolutions), OpenCV's dispatched loops, Mesa llvmpipe's vector width
for EGL rendering, and the thread count of reductions. Each
setting below forces one of those choices on this CPU in a fresh process, which computes:

- ``numpy``: elementwise transcendental functions and float32 reductions (dispatched SIMD);
- ``blas``: matmul, solve and SVD through numpy's OpenBLAS;
- ``torch``: a small transformer's forward, backward and 3 AdamW steps (ATen + MKL);
- ``conv``: MobileNetV2's layer kinds (a strided and a depthwise convolution), through oneDNN;
- ``opencv``: area resize, Telea inpainting, a Gaussian blur and a homography fit (OpenCV's dispatch);
- ``physics``: 400 MuJoCo steps of the robot scene under a fixed control;
- ``render``: the robot camera's RGB-D through MuJoCo's EGL renderer (Mesa llvmpipe here);
- ``trials``: the random baseline's trials (no torch: physics, IK, rendering, numpy) on the
  paper's Table 1 and 2 cells, ``--trials-per-cell`` each.

and prints, per setting, which digests differ from the reference and how many trial outcomes
(success) and final object states differ. Figures: docs/findings/2026-12-17-cpu-spread.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETTINGS: dict[str, dict[str, str]] = {
    "reference": {},
    "threads=1": {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    "numpy=X86_V2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
    "openblas=Sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "aten=default": {"ATEN_CPU_CAPABILITY": "default"},
    "mkl=SSE4_2": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
    "llvmpipe=128": {"LP_NATIVE_VECTOR_WIDTH": "128"},
    "mkl-cnr=AVX2": {"MKL_CBWR": "AVX2"},
    "onednn=AVX": {"ONEDNN_MAX_CPU_ISA": "AVX"},
    "opencv=AVX": {"OPENCV_CPU_DISABLE": "AVX2,FMA3,AVX_VNNI"},
    # what an AVX-512 CPU would be told to run this machine's (AVX2 + FMA) kernels: here, no change expected
    "cap=X86_V3": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Haswell",
                   "ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "ONEDNN_MAX_CPU_ISA": "AVX2",
                   "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX,AVX_VNNI", "LP_NATIVE_VECTOR_WIDTH": "256"},
}


def _digest(*arrays) -> str:
    h = hashlib.blake2b(digest_size=8)
    for a in arrays:
        h.update(a.tobytes())
    return h.hexdigest()


def probe(trials_per_cell: int) -> dict:
    """Digests of each computation in this process (run as ``--child``)."""
    import numpy as np

    rng = np.random.default_rng(0)
    x = rng.standard_normal((512, 512))
    out: dict = {"numpy": _digest(np.exp(x), np.sin(x), np.log1p(np.abs(x)), np.tanh(x.astype(np.float32)),
                                  np.float32(x.astype(np.float32).sum()), np.float32(np.linalg.norm(x.astype(np.float32))))}
    out["blas"] = _digest(x @ x.T, np.linalg.solve(x, x[:, 0]), np.linalg.svd(x[:128, :128], compute_uv=False))

    import torch

    torch.manual_seed(0)
    torch.set_num_threads(1)  # as the trials and training stages do
    layer = torch.nn.TransformerEncoderLayer(64, 4, 128, dropout=0.0, batch_first=True)
    opt = torch.optim.AdamW(layer.parameters(), lr=1e-3)
    inp = torch.randn(16, 7, 64)
    for _ in range(3):
        opt.zero_grad()
        loss = layer(inp).square().mean()
        loss.backward()
        opt.step()
    out["torch"] = _digest(*(p.detach().numpy() for p in layer.parameters()), layer(inp).detach().numpy())
    conv = torch.nn.Sequential(torch.nn.Conv2d(3, 32, 3, stride=2), torch.nn.ReLU6(), torch.nn.Conv2d(32, 32, 3, groups=32))
    with torch.no_grad():  # MobileNetV2's layer kinds, through oneDNN as the features stage runs them
        out["conv"] = _digest(conv(torch.randn(2, 3, 128, 224)).numpy())
    import cv2

    img = (rng.uniform(0, 255, (256, 456, 3))).astype(np.uint8)
    mask = np.zeros(img.shape[:2], np.uint8)
    mask[100:160, 200:280] = 255
    pts = rng.uniform(0, 400, (40, 2)).astype(np.float32)
    hom, _ = cv2.findHomography(pts, pts * 1.01 + 3.0)
    out["opencv"] = _digest(cv2.resize(img, (224, 128), interpolation=cv2.INTER_AREA),
                            cv2.inpaint(img, mask, 3, cv2.INPAINT_TELEA), cv2.GaussianBlur(img.astype(np.float32), (5, 5), 1.2),
                            hom)
    out["aten"] = torch.backends.cpu.get_cpu_capability()

    import mujoco

    from palmcast.world.robot import RobotScene, SceneParams

    scene = RobotScene.make("open_door", 0, SceneParams(randomize_camera=False))
    rgb, depth = scene.render_rgbd()
    out["render"] = _digest(rgb, depth)
    scene.data.ctrl[:] = 0.3 * np.sin(np.arange(scene.model.nu))
    for _ in range(400):
        mujoco.mj_step(scene.model, scene.data)
    out["physics"] = _digest(scene.data.qpos, scene.data.qvel)
    from palmcast.trials.outputs import gl_renderer

    out["renderer"] = gl_renderer()  # what the trials stage records
    out.update(_trials(trials_per_cell))
    return out


def _trials(per_cell: int) -> dict:
    """The random baseline's trials on Table 1 and 2: success per trial and a digest of each final state."""
    import tempfile

    import numpy as np

    from palmcast.deploy.inverse_projection import CameraCalibration
    from palmcast.trials.policies import RandomPolicy
    from palmcast.trials.runner import TrialsConfig, run_trials
    from palmcast.world.robot import RobotScene, SceneParams

    scene = RobotScene.make("open_door", 0, SceneParams(randomize_camera=False))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "calibration.json"
        p.write_text(json.dumps({"K": scene.camera_intrinsics().tolist(), "image_size": list(scene.image_size),
                                 "camera_to_base": scene.camera_to_base().tolist()}))
        calib = CameraCalibration.from_json(p)
    rng = np.random.default_rng(0)
    n, t = 40, 7
    traj = np.zeros((n, t, 8), np.float32)
    traj[:, :, :2] = rng.uniform(0.3, 0.7, (n, 1, 2)) + np.cumsum(rng.normal(0, 0.02, (n, t, 2)), 1)
    traj[:, :, 2] = 0.3
    traj[:, :, 5:8] = rng.normal(0, 0.3, (n, 1, 3))
    cfg = TrialsConfig.from_params({"trials_per_cell": per_cell, "table3_trials": 1, "seed": 0,
                                    "suites": ["table1", "table2"], "examples": 0,
                                    "execute": {"depth_rule": "surface", "surface_rows": 3, "grasp_at": "reach"}})
    policy = RandomPolicy(traj, np.ones((n, t), bool), cfg.table_xy)
    t0 = time.monotonic()
    results, _ = run_trials("random", cfg.specs("random"), policy, calib, cfg)
    return {"success": [int(r.success) for r in results],
            "final": [hashlib.blake2b(json.dumps(r.row()["final_state"]).encode(), digest_size=4).hexdigest() for r in results],
            "trial_seconds": round((time.monotonic() - t0) / max(1, len(results)), 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials-per-cell", type=int, default=2)
    ap.add_argument("--settings", default=",".join(SETTINGS), help=f"comma-separated, from {', '.join(SETTINGS)}")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(probe(args.trials_per_cell)))
        return 0
    names = args.settings.split(",")
    bad = [n for n in names if n not in SETTINGS]
    if bad:
        ap.error(f"unknown settings {bad}; valid: {', '.join(SETTINGS)}")
    results = {}
    for name in ["reference", *(n for n in names if n != "reference")]:
        env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), **SETTINGS[name])
        p = subprocess.run([sys.executable, __file__, "--child", "--trials-per-cell", str(args.trials_per_cell)],
                           capture_output=True, text=True, env=env, cwd=ROOT)
        if p.returncode != 0:
            print(f"{name}: failed: {p.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
            continue
        results[name] = json.loads(p.stdout.strip().splitlines()[-1])
    ref = results["reference"]
    print(f"load average {os.getloadavg()[0]:.1f}; renderer {ref['renderer']}; ATen {ref['aten']}; "
          f"{len(ref['success'])} random-baseline trials, {ref['trial_seconds']} s each")
    cols = ("numpy", "blas", "torch", "conv", "opencv", "physics", "render")
    print("| setting | " + " | ".join(cols) + " | successes | outcomes differing | final states differing |")
    print("|---" * (len(cols) + 4) + "|")
    for name, r in results.items():
        same = ["=" if r[c] == ref[c] else "DIFFERS" for c in cols]
        outcomes = sum(a != b for a, b in zip(r["success"], ref["success"], strict=True))
        finals = sum(a != b for a, b in zip(r["final"], ref["final"], strict=True))
        print(f"| {name} (ATen {r['aten']}) | " + " | ".join(same) +
              f" | {sum(r['success'])}/{len(r['success'])} | {outcomes} | {finals} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
