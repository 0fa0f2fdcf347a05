"""The pydantic schema of pipeline.yaml (see docs/engine.md for the reference).

Only the shape is checked here; cross-references (stage names, outputs,
cycles, profile bindings) are checked by ``resolve.resolve`` for the active profile.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, field_validator

from palmcast.engine.spec import MAX_NAME, MAX_SHARDS, MAX_VARIANTS

Name = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_-]*$", max_length=MAX_NAME)]
OutputName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z_][A-Za-z0-9_-]*$", max_length=MAX_NAME)]
Variant = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=MAX_NAME)]
ParamPath = Annotated[str, StringConstraints(pattern=r"^[A-Za-z_][A-Za-z0-9_-]*(\.[A-Za-z_][A-Za-z0-9_-]*)*$")]
TypePath = Annotated[str, StringConstraints(pattern=r"^([A-Za-z_][A-Za-z0-9_-]*|\*)(\.([A-Za-z_][A-Za-z0-9_-]*|\*))*$")]
Entry = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_./-]+\.py(:[A-Za-z_][A-Za-z0-9_]*)?$")]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class ResourcesSpec(Strict):
    """What one unit of the stage reserves on the executor (see ``resources.Resources``)."""

    cpus: Annotated[float, Field(ge=0)] | None = None
    gpus: Annotated[float, Field(ge=0)] | None = None
    memory_gb: Annotated[float, Field(ge=0)] | None = None


class StageSpec(Strict):
    """One stage (a template when it has ``foreach``)."""

    entry: Entry | None = None
    merge: Annotated[str, StringConstraints(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = "merge"
    params: ParamPath | list[ParamPath] | None = None
    inputs: dict[OutputName, str | None] = Field(default_factory=dict)
    outputs: list[OutputName] = Field(min_length=1)
    deps: list[str] = Field(default_factory=list)
    imports: list[ParamPath] = Field(default_factory=list)
    foreach: (Annotated[dict[Variant, dict[str, Any]], Field(max_length=MAX_VARIANTS)]
              | Annotated[list[Variant], Field(max_length=MAX_VARIANTS)] | Name | None) = None
    shards: Annotated[int, Field(ge=1, le=MAX_SHARDS)] | ParamPath | None = None
    profiles: list[Name] | None = None
    publish: str | dict[OutputName, str] | None = None
    resources: ResourcesSpec | None = None
    types: dict[TypePath, str] | None = None  # param path -> type expression (params_schema.py)

    @field_validator("outputs")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        dup = sorted({x for x in v if v.count(x) > 1})
        if dup:
            raise ValueError(f"duplicate output names {dup}")
        return v

    @field_validator("foreach")
    @classmethod
    def _nonempty(cls, v: Any) -> Any:
        if isinstance(v, dict | list) and not v:
            raise ValueError("foreach must list at least one variant")
        if isinstance(v, list) and len(set(v)) != len(v):
            raise ValueError("duplicate variant names")
        return v


class ProfileSpec(Strict):
    """Parameters and input bindings of one profile."""

    extends: Name | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    inputs: dict[str, str | None] = Field(default_factory=dict)  # "stage.input" or "stage[variant].input"
    sized_for_gpu: bool | None = None  # `run` notes, on a machine without a CUDA device, that it will be slow


class PipelineSpec(Strict):
    """The whole file."""

    version: Annotated[int, Field(ge=1, le=1)] = 1
    default_profile: Name | None = None
    publish_roots: list[str] | None = None  # directories publish may write below (default [reports])
    profiles: dict[Name, ProfileSpec] = Field(min_length=1)
    stages: dict[Name, StageSpec] = Field(min_length=1)
