"""The device parameter on a machine without CUDA: auto is the CPU, a requested GPU is one clear line,
checkpoints written with CUDA tensors load on the CPU, and the device paths (DataLoader workers,
decode threads, bf16) leave CPU results as they were."""

from __future__ import annotations

import dataclasses
import hashlib
import io
from pathlib import Path

import numpy as np
import pytest
import torch
from synthetic import make_split
from test_stages import tiny_study  # noqa: F401, F811 - the fixture
from test_train import small_cfgs

from palmcast.features import BackboneConfig, encode_images, encode_loaded, load_backbone
from palmcast.features.errors import FeaturesError
from palmcast.forecast.checkpoint import (
    checkpoint_dict,
    load_checkpoint,
    save_checkpoint,
)
from palmcast.forecast.evaluation import EvaluateParams
from palmcast.forecast.model import (
    TrajectoryModel,
)
from palmcast.forecast.train import make_dataset, train_model
from palmcast.runtime.device import (
    DeviceError,
    check_device_name,
    device_record,
    fits_in_memory,
    resolve_device,
)

REPO = Path(__file__).resolve().parents[2]
no_cuda = pytest.mark.skipif(torch.cuda.is_available(), reason="checks the behaviour of a machine without CUDA")


def _digest(model) -> str:
    buf = io.BytesIO()
    torch.save(checkpoint_dict(model), buf)
    return hashlib.sha256(buf.getvalue()).hexdigest()


@pytest.fixture(scope="module")
def dataset():
    sp = make_split(96, 0)
    return make_dataset(sp.first, None, sp.traj, sp.valid, np.arange(96))


# ------------------------------------------------------------------------------ resolution


@no_cuda
def test_auto_is_the_cpu_and_a_requested_gpu_is_one_line():
    assert resolve_device("auto", "train.device") == torch.device("cpu")
    assert resolve_device("CPU", "train.device") == torch.device("cpu")
    for name in ("cuda", "cuda:0", "cuda:1"):
        with pytest.raises(DeviceError) as e:
            resolve_device(name, "features.device")
        msg = str(e.value)
        assert "\n" not in msg and msg.startswith(f"features.device={name!r}: no CUDA device here")
        assert "set features.device to auto or cpu" in msg
    with pytest.raises(DeviceError, match=r"evaluate.device='gpu': not a device; valid: auto .*cuda:N"):
        check_device_name("gpu", "evaluate.device")
    with pytest.raises(DeviceError, match="not a device"):
        EvaluateParams.from_params({"device": "tpu"})
    assert device_record(torch.device("cpu")) == {"device": "cpu", "torch_version": torch.__version__,
                                                  "cuda_version": torch.version.cuda}


def test_a_gpu_index_beyond_the_machine_names_the_valid_ones(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto", "train.device") == torch.device("cuda", 0)
    assert resolve_device("cuda:1", "train.device") == torch.device("cuda", 1)
    with pytest.raises(DeviceError, match=r"train.device='cuda:2': this machine has 2 CUDA device\(s\), cuda:0 to cuda:1"):
        resolve_device("cuda:2", "train.device")


@no_cuda
@pytest.mark.parametrize("stage", ["train", "features", "evaluate"])
def test_stages_stop_on_an_absent_gpu_before_reading_any_input(tmp_path, stage):
    """The inputs do not exist: the device error must come before anything is read."""
    import importlib

    from palmcast.engine import StageContext

    module = importlib.import_module(f"stages.{stage}")
    missing = tmp_path / "missing"
    ctx = StageContext(name=stage, params={"device": "cuda"}, workdir=tmp_path, outputs={"x": tmp_path / "x"},
                       inputs={k: missing for k in ("features", "labels", "clips", "model")}, show_progress=False)
    with pytest.raises(DeviceError, match=f"^{stage}.device='cuda': no CUDA device here"):
        module.run(ctx)
    assert not (tmp_path / "x").exists()


# ---------------------------------------------------------------------------- checkpoints


def _save_as_cuda(obj, path: Path, monkeypatch) -> None:
    """torch.save with every storage tagged 'cuda:0', as a GPU process writes it."""
    with monkeypatch.context() as m:
        m.setattr(torch.serialization, "location_tag", lambda storage: "cuda:0")
        torch.save(obj, path)


@no_cuda
def test_a_checkpoint_saved_with_cuda_tensors_loads_on_the_cpu(tmp_path, monkeypatch):
    mc, _ = small_cfgs()
    torch.manual_seed(0)
    model = TrajectoryModel(mc)
    path = tmp_path / "checkpoint.pt"
    _save_as_cuda(checkpoint_dict(model), path, monkeypatch)
    with pytest.raises(RuntimeError, match="CUDA"):  # the file really names the GPU
        torch.load(path, weights_only=True)
    back = load_checkpoint(path)
    assert next(back.parameters()).device.type == "cpu"
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), back.state_dict().values(), strict=True))


@no_cuda
def test_a_training_state_written_on_a_gpu_resumes_on_the_cpu(tmp_path, monkeypatch, dataset):
    """A run stopped after epoch 1 whose state holds CUDA tensors resumes here and ends as an uninterrupted run."""
    mc, tc = small_cfgs(epochs=3)
    ref, _ = train_model(mc, tc, dataset, device="cpu")
    state = tmp_path / "state.pt"
    calls = []

    def stop_in_epoch_2(line: str) -> None:
        calls.append(line)
        if len(calls) == 2:  # logged after epoch 2's row, before its state is written
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_model(mc, tc, dataset, state_path=state, log=stop_in_epoch_2, device="cpu")
    st = torch.load(state, weights_only=True)
    assert st["epoch"] == 1
    _save_as_cuda(st, state, monkeypatch)
    with pytest.raises(RuntimeError, match="CUDA"):
        torch.load(state, weights_only=True)
    lines: list[str] = []
    resumed, hist = train_model(mc, tc, dataset, state_path=state, log=lines.append, device="auto")
    assert lines[0].startswith("resuming after epoch 1") and len(hist) == 3
    assert _digest(resumed) == _digest(ref)


# ------------------------------------------------------------------ CPU results stay the same


@no_cuda
def test_auto_equals_cpu_and_dataloader_workers_change_nothing(dataset):
    mc, tc = small_cfgs(epochs=2)
    cpu, h_cpu = train_model(mc, tc, dataset, device="cpu")
    auto, h_auto = train_model(mc, tc, dataset, device="auto")
    workers, h_workers = train_model(mc, tc, dataset, device="cpu", workers=2)  # the CUDA path's loader
    assert _digest(cpu) == _digest(auto) == _digest(workers)
    assert h_cpu == h_auto == h_workers
    assert np.array_equal(cpu.sample_batch(dataset.first[:3], None, 4, 0), auto.sample_batch(dataset.first[:3], None, 4, 0))


def test_evaluate_samples_on_the_models_device(dataset):
    mc, tc = small_cfgs(epochs=1)
    model, _ = train_model(mc, tc, dataset, device="cpu")
    a = model.sample_batch(dataset.first[:5], None, 3, 7)
    b = model.to("cpu").sample_batch(dataset.first[:5], None, 3, 7)
    assert a.shape == (5, 3, 7, 8) and np.array_equal(a, b)


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 255, (60 + i, 80, 3), dtype=np.uint8) for i in range(11)]


def test_decode_threads_keep_the_order_and_the_tokens(images):
    bb = load_backbone(BackboneConfig(arch="resnet18", weights="none", input_size=(64, 64), batch_size=3), "auto")
    one = encode_images(bb, images, workers=1)
    many = encode_loaded(bb, lambda i: images[i], len(images), workers=4)
    assert one.shape == (11, 4, 512) and np.array_equal(one, many)

    def broken(i: int) -> np.ndarray:
        if i == 7:
            raise FeaturesError("frame 7: cannot read image")
        return images[i]

    with pytest.raises(FeaturesError, match="frame 7"):
        encode_loaded(bb, broken, len(images), workers=3)


def test_bf16_autocast_keeps_the_tokens_close_to_float32(images):
    """What BF16_ARCHS claims, measured with the CPU's bf16 autocast on the ImageNet weights."""
    bb = load_backbone(BackboneConfig(input_size=(128, 128), batch_size=4))
    assert bb.bf16 is False  # load_backbone turns bf16 on for CUDA only
    # square crops: the claim is the backbone's, so no padding band (features.fit) enters the measure
    square = [im[:, :im.shape[0]] for im in images[:4]]
    fp32 = encode_images(bb, square).astype(np.float32)
    bf16 = encode_images(dataclasses.replace(bb, bf16=True), square).astype(np.float32)
    assert not np.array_equal(fp32, bf16)  # it did compute in bf16
    rel = np.linalg.norm(bf16 - fp32) / np.linalg.norm(fp32)
    cos = (bf16 * fp32).sum(-1) / (np.linalg.norm(bf16, axis=-1) * np.linalg.norm(fp32, axis=-1) + 1e-9)
    assert rel < 0.05 and np.median(cos) > 0.998


# --------------------------------------------------------------------------- out of memory


def test_out_of_memory_names_the_parameter_to_lower(dataset, monkeypatch, images):
    with pytest.raises(DeviceError, match=r"^train.train.batch_size=8: a batch does not fit in GPU memory; "
                                          r"lower train.train.batch_size$"):
        with fits_in_memory(torch.device("cpu"), "train.train.batch_size", 8):
            raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB")

    def oom(*args, **kwargs):
        raise torch.OutOfMemoryError("CUDA out of memory")

    mc, tc = small_cfgs(epochs=1)
    with monkeypatch.context() as m:
        m.setattr(TrajectoryModel, "forward", oom)
        with pytest.raises(DeviceError, match="lower train.train.batch_size"):
            train_model(mc, tc, dataset, device="cpu")
    bb = load_backbone(BackboneConfig(arch="resnet18", weights="none", input_size=(64, 64), batch_size=3))
    monkeypatch.setattr(bb.model, "forward_tokens", oom)
    with pytest.raises(DeviceError, match="features.batch_size=3: .*; lower features.batch_size"):
        encode_images(bb, images)


# ------------------------------------------------------------------------------------ keys


def test_the_resolved_device_is_not_in_the_key_the_requested_one_is(tmp_path, monkeypatch):
    """docs/engine.md, "Devices and keys": the engine keys the recipe (the device param as written,
    the torch build among the packages), never what ``auto`` found on the machine."""
    from palmcast.engine.keys import KeyMaker
    from palmcast.engine.resolve import resolve
    from palmcast.engine.spec import load_spec

    spec = load_spec(REPO / "pipeline.yaml", None)
    maker = KeyMaker(REPO, tmp_path)

    def key(overrides=(), cuda=False):
        monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
        return maker.keys(resolve(spec, "smoke", list(overrides)), ["train[uncond]"])["train[uncond]"]

    auto = key()
    assert auto.components["params"]["device"] == "auto"
    assert auto.components["packages"]["torch"] == torch.__version__  # a CUDA build of torch: other keys
    assert key(cuda=True).key == auto.key
    assert key(["train.device=cpu"]).key != auto.key != key(["train.device=cuda"]).key
    assert key(["evaluate.device=cpu"]).key == auto.key  # another stage's device: not train's business


def test_a_cpu_checkpoint_names_no_device(tmp_path):
    """Checkpoints are written from CPU tensors: their bytes do not depend on where the model was."""
    mc, _ = small_cfgs()
    torch.manual_seed(0)
    model = TrajectoryModel(mc)
    save_checkpoint(model, tmp_path / "checkpoint.pt")
    data = (tmp_path / "checkpoint.pt").read_bytes()
    assert b"cuda" not in data and load_checkpoint(tmp_path / "checkpoint.pt").cfg == model.cfg


def test_compile_trains_the_same_model_and_saves_plain_names(dataset, tmp_path, monkeypatch):
    """train.compile: the model goes through TorchDynamo (here with its eager backend: Inductor's C++
    compile takes minutes on 2 cores), saves plain parameter names and trains as eager does."""
    calls = []
    real = torch.compile

    def dynamo_only(model, **kw):
        calls.append(type(model).__name__)
        return real(model, backend="eager", **kw)

    monkeypatch.setattr(torch, "compile", dynamo_only)
    mc, tc = small_cfgs(epochs=1)
    eager, h_eager = train_model(mc, tc, dataset, device="cpu")
    compiled, h_compiled = train_model(mc, tc, dataset, device="cpu", compile=True)
    assert calls == ["TrajectoryModel"]
    save_checkpoint(compiled, tmp_path / "checkpoint.pt")
    back = load_checkpoint(tmp_path / "checkpoint.pt")
    assert list(back.state_dict()) == list(eager.state_dict())  # no "_orig_mod." prefixes
    assert abs(h_compiled[0]["train_loss"] - h_eager[0]["train_loss"]) < 0.05 * abs(h_eager[0]["train_loss"])


@no_cuda
def test_the_pipelines_device_params_reach_the_stages(tmp_path, tiny_study):  # noqa: F811
    """features, train and evaluate with their params as pipeline.yaml resolves them (device: auto)."""
    from test_stages import _ctx

    from palmcast.engine.resolve import resolve
    from palmcast.engine.spec import load_spec
    from stages import evaluate as evaluate_stage
    from stages import features as features_stage
    from stages import train as train_stage

    plan = resolve(load_spec(REPO / "pipeline.yaml", None), "tiny", [
        "features.backbone=imagenet", "features.remove_hands=false", "features.align_goal=false", "features.shards=1",
        "features.input_size=[64, 64]",
        "train.train.epochs=1", "train.model.d_model=16", "train.model.cvae_hidden=16", "evaluate.figures=0"])
    params = {name: plan.instances[name].params for name in ("features", "train[goal]", "evaluate[goal]")}
    assert {params["features"]["device"], params["train[goal]"]["device"], params["evaluate[goal]"]["device"]} == {"auto"}
    clips, labels = tiny_study
    feats = _ctx(tmp_path, "features", params["features"], {"clips": clips, "labels": labels}, "features")
    features_stage.run(feats)
    ins = {"features": tmp_path / "features", "labels": labels}
    train = _ctx(tmp_path, "model", params["train[goal]"], ins, "model", variant="goal")
    train_stage.run(train)
    ev = _ctx(tmp_path, "metrics", params["evaluate[goal]"], {**ins, "model": tmp_path / "model"}, "metrics", variant="goal")
    evaluate_stage.run(ev)
    for ctx in (feats, train, ev):
        assert ctx.metrics["device"] == "cpu" and ctx.metrics["torch_version"] == torch.__version__
    assert feats.metrics["bf16"] is False
    with pytest.raises(ValueError, match="train.compile='yes': must be true or false"):
        train_stage.run(_ctx(tmp_path, "m2", {**params["train[goal]"], "compile": "yes"}, ins, "model"))
