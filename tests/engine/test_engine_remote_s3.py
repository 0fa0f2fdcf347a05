"""Remotes on a real S3-compatible server: moto's standalone server, started by the fixture on
127.0.0.1 with a free port and stopped at the end. push, pull and run --pull against it, and the
faults: the server gone mid-push (a relay in front of it killed, so the server keeps what it had)
then pushed again; a flipped or truncated object; half the entries missing; concurrent pushers;
wrong credentials; gc --remote."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from engine_helpers import cli, counts, env, run, write
from remote_helpers import CREDS, Relay, S3Server, clone

from palmcast.engine import remote, remote_fs

pytest.importorskip("s3fs")
ALL = {"gen", "mid", "leaf", "side", "fan[a]", "fan[b]", "shardy"}


@pytest.fixture(scope="module")
def server() -> Iterator[S3Server]:
    s = S3Server()
    yield s
    s.stop()


@pytest.fixture
def bucket(server: S3Server, request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    for k, v in CREDS.items():
        monkeypatch.setenv(k, v)
    name = "t-" + "".join(c if c.isalnum() else "-" for c in request.node.name.lower())[:50].strip("-")
    server.client().create_bucket(Bucket=name)
    return name


def _add(root: Path, bucket: str, endpoint: str, name: str = "s3") -> None:
    code, _out, err = cli(root, "remote", "add", name, f"s3://{bucket}/cache", "--endpoint-url", endpoint)
    assert code == 0, err


def _keys(server: S3Server, bucket: str, prefix: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for page in server.client().get_paginator("list_objects_v2").paginate(Bucket=bucket, Prefix=f"cache/{prefix}"):
        out.update({o["Key"]: o["Size"] for o in page.get("Contents", [])})
    return out


def _cloned(proj: Path, tmp_path: Path, bucket: str, endpoint: str, name: str = "clone") -> Path:
    c = clone(proj, tmp_path / name)
    _add(c, bucket, endpoint)
    return c


def _built(rec: dict) -> set[str]:
    return {n for n, s in rec["stages"].items() if s["action"] == "built"}


def _secret_nowhere(*roots: Path) -> None:
    secret = CREDS["AWS_SECRET_ACCESS_KEY"].encode()
    for root in roots:
        for p in root.rglob("*"):
            if p.is_file() and not p.is_symlink():
                assert secret not in p.read_bytes(), p


def test_push_pull_run_pull_against_s3(proj: Path, tmp_path: Path, server: S3Server, bucket: str) -> None:
    _add(proj, bucket, server.url)
    code, out, err = cli(proj, "push")
    assert code == 0 and "pushed 9 artifacts" in out, err
    entries = _keys(server, bucket, "entries/")
    assert len(entries) == 9
    code, out, _ = cli(proj, "push")
    assert "pushed 0 artifacts (0 new objects" in out
    c = _cloned(proj, tmp_path, bucket, server.url)
    code, out, _ = cli(c, "status", "--remote")
    assert sum("remote 's3' can supply it" in line for line in out.splitlines()) == len(ALL)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and all(s["action"] == "reused" for s in rec["stages"].values()), rec["_err"]
    assert counts(c) == {} and cli(c, "verify")[0] == 0
    _secret_nowhere(proj, c)


def test_server_gone_mid_push_then_push_again(proj: Path, tmp_path: Path, server: S3Server, bucket: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    relay = Relay(server.port)
    _add(proj, bucket, relay.url)
    monkeypatch.setattr(remote, "BATCH_BYTES", 1)  # one object a request batch
    real = remote_fs.FsspecBackend.put_many
    calls = {"n": 0}

    def dying(self: remote_fs.FsspecBackend, items: dict[str, bytes]) -> None:
        calls["n"] += 1
        if calls["n"] == 4:
            relay.kill()  # to the client the server is gone: connections reset, then refused
        real(self, items)

    monkeypatch.setattr(remote_fs.FsspecBackend, "put_many", dying)
    code, _out, err = cli(proj, "push")
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"palmcast: remote 's3' (s3://{bucket}/cache at {relay.url}): cannot be reached"), err
    assert _keys(server, bucket, "entries/") == {}  # objects first: nothing visible
    assert len(_keys(server, bucket, "objects/")) == 3  # the three batches sent before it went
    relay.start()
    code, out, err = cli(proj, "push")
    assert code == 0 and "pushed 9 artifacts" in out, err
    c = _cloned(proj, tmp_path, bucket, server.url)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and counts(c) == {} and "refused" not in rec["_err"], rec["_err"]
    relay.kill()


@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_damaged_s3_object_refused_and_rebuilt(proj: Path, tmp_path: Path, server: S3Server, bucket: str, damage: str) -> None:
    _add(proj, bucket, server.url)
    assert cli(proj, "push")[0] == 0
    m = json.loads((proj / "artifacts" / "latest" / "smoke" / "mid" / "manifest.json").read_text())
    name = "cache/" + remote.object_name(m["outputs"]["out"]["digest"])
    s3 = server.client()
    data = s3.get_object(Bucket=bucket, Key=name)["Body"].read()
    s3.put_object(Bucket=bucket, Key=name, Body=bytes([data[0] ^ 0x20]) + data[1:] if damage == "flip" else data[:-3])
    c = _cloned(proj, tmp_path, bucket, server.url)
    rec = run(c, "--pull")
    assert rec["_code"] == 0, rec["_err"]
    lines = [ln for ln in rec["_err"].splitlines() if ln.startswith("palmcast:") and "refused" in ln]
    assert len(lines) == 1 and "refused mid (" in lines[0] and "differ from the manifest digest" in lines[0], rec["_err"]
    assert _built(rec) == {"mid"} and counts(c) == {"mid": 1}
    assert cli(c, "verify")[0] == 0


def test_half_the_s3_remote_missing(proj: Path, tmp_path: Path, server: S3Server, bucket: str) -> None:
    _add(proj, bucket, server.url)
    assert cli(proj, "push")[0] == 0
    latest = json.loads((proj / "artifacts" / "latest" / "smoke.json").read_text())
    gone = {"leaf", "fan[b]", "side", "shardy"}
    s3 = server.client()
    for s in gone:
        s3.delete_object(Bucket=bucket, Key="cache/" + remote.entry_name(latest[s]["key"]))
    c = _cloned(proj, tmp_path, bucket, server.url)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and "refused" not in rec["_err"], rec["_err"]
    assert _built(rec) == gone
    # shardy was built from its shards, which the remote still had
    assert set(counts(c)) == {"leaf", "fan[b]", "side", "shardy#merge"}


def test_concurrent_pushers_to_s3(proj: Path, tmp_path: Path, server: S3Server, bucket: str) -> None:
    _add(proj, bucket, server.url)
    other = tmp_path / "other"
    shutil.copytree(proj, other, symlinks=True)
    procs = [subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(p), "push"], env=env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for p in (proj, other, proj)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    entries = _keys(server, bucket, "entries/")
    assert len(entries) == 9
    s3 = server.client()
    for k in entries:
        key = k.rsplit("/", 1)[1][:-5]
        assert not isinstance(remote.open_envelope(key, s3.get_object(Bucket=bucket, Key=k)["Body"].read()), str)
    c = _cloned(proj, tmp_path, bucket, server.url)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and counts(c) == {} and "refused" not in rec["_err"]


def test_gc_remote_on_s3(proj: Path, tmp_path: Path, server: S3Server, bucket: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from palmcast.engine import remote_gc

    _add(proj, bucket, server.url)
    assert cli(proj, "push")[0] == 0
    stranger = tmp_path / "stranger"
    shutil.copytree(proj, stranger, symlinks=True)
    write(stranger, "data/in.txt", "another project\n")
    assert run(stranger)["_code"] == 0 and cli(stranger, "push")[0] == 0
    assert len(_keys(server, bucket, "entries/")) == 17
    monkeypatch.setattr(remote_gc, "GRACE_S", -1.0)
    n_obj = len(_keys(server, bucket, "objects/"))
    code, out, err = cli(proj, "gc", "--remote", "s3")
    assert code == 0 and "removed 8 entries and" in out, err
    assert len(_keys(server, bucket, "entries/")) == 9 and len(_keys(server, bucket, "objects/")) < n_obj
    c = _cloned(proj, tmp_path, bucket, server.url)
    rec = run(c, "--pull")
    assert rec["_code"] == 0 and counts(c) == {} and "refused" not in rec["_err"]


@pytest.fixture
def auth_server(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[S3Server, dict[str, str]]]:
    """A server that checks credentials (after the three requests that create its user)."""
    s = S3Server(auth_after=3)
    iam = s.client("iam")
    iam.create_user(UserName="ci")
    iam.put_user_policy(UserName="ci", PolicyName="all", PolicyDocument=json.dumps(
        {"Version": "2012-10-17", "Statement": [{"Effect": "Allow", "Action": "*", "Resource": "*"}]}))
    k = iam.create_access_key(UserName="ci")["AccessKey"]
    good = {"AWS_ACCESS_KEY_ID": k["AccessKeyId"], "AWS_SECRET_ACCESS_KEY": k["SecretAccessKey"], "AWS_DEFAULT_REGION": "us-east-1"}
    s.client(aws_access_key_id=good["AWS_ACCESS_KEY_ID"], aws_secret_access_key=good["AWS_SECRET_ACCESS_KEY"]).create_bucket(Bucket="auth")
    yield s, good
    s.stop()


def test_wrong_credentials_are_one_line(proj: Path, auth_server: tuple[S3Server, dict[str, str]],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    server, good = auth_server
    _add(proj, "auth", server.url)
    for k, v in good.items():
        monkeypatch.setenv(k, v)
    wrong = {"AWS_SECRET_ACCESS_KEY": "not-the-secret-4242"}, {"AWS_ACCESS_KEY_ID": "AKIANOSUCHKEY0000000"}
    for bad in wrong:
        for k, v in bad.items():
            monkeypatch.setenv(k, v)
        for argv in (("push",), ("pull",), ("status", "--remote")):
            if argv == ("pull",):
                key = json.loads((proj / "artifacts" / "latest" / "smoke.json").read_text())["leaf"]["key"]
                shutil.rmtree(proj / "artifacts" / key[:2] / key, ignore_errors=True)  # something to pull
            code, out, err = cli(proj, *argv)
            line = err.strip()
            assert code == 1 and len(line.splitlines()) == 1, (bad, argv, err)
            assert line.startswith(f"palmcast: remote 's3' (s3://auth/cache at {server.url}): credentials refused ("), line
            for v in bad.values():
                assert v not in err and v not in out
            assert good["AWS_SECRET_ACCESS_KEY"] not in err
        for k, v in good.items():
            monkeypatch.setenv(k, v)
    code, out, err = cli(proj, "push")  # the right credentials: all but the leaf removed above
    assert code == 0 and "pushed 8 artifacts" in out and "1 not built here" in out, err
    assert os.environ["AWS_SECRET_ACCESS_KEY"].encode() not in (proj / ".palmcast" / "remotes.json").read_bytes()
