"""Hydra composition order: experiment/ presets beat tuned/ and config.yaml; tuned/ beats algo/."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, ListConfig, OmegaConf

import ras_torchrl.config  # noqa: F401  (registers the schema the yaml files name)

CONF = Path(__file__).resolve().parents[1] / "conf"
PRESETS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
TUNED = sorted(p.stem for p in (CONF / "tuned").glob("*.yaml"))


def composed(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=overrides)


def leaves(node, prefix=""):
    """``(dotted key, value)`` of every non-dict value of ``node``, lists whole."""
    for key, value in node.items():
        if prefix == "" and key == "defaults":
            continue
        path = f"{prefix}{key}"
        if isinstance(value, DictConfig):
            yield from leaves(value, f"{path}.")
        else:
            yield path, OmegaConf.to_container(value) if isinstance(value, ListConfig) else value


def assert_wins(cfg, file):
    found = list(leaves(OmegaConf.load(file)))
    wrong = {k: (v, OmegaConf.select(cfg, k)) for k, v in found if OmegaConf.select(cfg, k) != v}
    assert not wrong, f"{file.name}: (set, composed) {wrong}"


def test_there_are_presets():
    assert "quick" in PRESETS and TUNED


@pytest.mark.parametrize("preset", PRESETS)
def test_every_value_of_a_preset_arrives(preset):
    assert_wins(composed([f"experiment={preset}"]), CONF / "experiment" / f"{preset}.yaml")


@pytest.mark.parametrize("tuned", TUNED)
def test_every_value_of_a_tuned_file_beats_the_algo_defaults(tuned):
    algo, env = tuned.split("_", 1)
    assert_wins(composed([f"algo={algo}", f"env={env}"]), CONF / "tuned" / f"{tuned}.yaml")
