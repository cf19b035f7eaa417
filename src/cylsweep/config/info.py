"""The file of `cylsweep info`: dimensional θ and, optionally, a dimensional test input."""

from __future__ import annotations

from pathlib import Path

from pydantic import (
    ConfigDict,
)

from cylsweep.config.blocks import InputBlock, ThetaBlock
from cylsweep.config.loading import Block, parse, read_yaml


class InfoConfig(Block):
    """A file for `cylsweep info`: dimensional θ and, optionally, a dimensional test input.

    Other top-level blocks (those of a sweep job or an experiment) are allowed and ignored here,
    so one file can serve several commands.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    theta: ThetaBlock
    input: InputBlock | None = None


def load_info_config(path: str | Path) -> InfoConfig:
    """Read and validate the file of `cylsweep info`.

    **Arguments:**

    - `path`: a YAML file with a `theta` block (dimensional θ) and optionally an `input`
      block (a dimensional test input); other top-level blocks are ignored, so a job or
      experiment file may serve.

    **Returns:** the validated `InfoConfig`.

    **Raises:** `ConfigError`, one line naming the file and the key path, if the file cannot
    be read or parsed, or a value is not valid.
    """
    return parse(InfoConfig, read_yaml(path), path)
