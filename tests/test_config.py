from pathlib import Path

import pytest

from rfqd_jax.config import Config, ConfigError, config_from_dict, config_to_dict, load_config, parse_overrides
from rfqd_jax.train import default_config_path

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments" / "configs"


def test_defaults_round_trip_through_a_plain_mapping():
    config = Config()
    assert config_from_dict(config_to_dict(config)) == config


def test_overrides_parse_yaml_values_and_nest():
    assert parse_overrides(["loop.budget=20", "model.hidden_sizes=[8, 8]", "arena.kind=room"]) == {
        "loop": {"budget": 20},
        "model": {"hidden_sizes": [8, 8]},
        "arena": {"kind": "room"},
    }
    config = load_config(overrides=["model.hidden_sizes=[8, 8]", "arena.columns=[[1, 2]]", "variation.iso_sigma=1"])
    assert config.model.hidden_sizes == (8, 8) and config.arena.columns == ((1.0, 2.0),)
    assert isinstance(config.variation.iso_sigma, float)


@pytest.mark.parametrize(
    "override,message",
    [
        ("selection.constraint=hard", "selection.constraint: 'hard' is not allowed; allowed values: none, minimal"),
        ("world.backend=gpu", "world.backend: 'gpu' is not allowed; allowed values: mujoco, mjx"),
        ("loop.budget=1.5", "loop.budget: expected an integer"),
        ("loop.budget=true", "loop.budget: expected an integer"),
        ("arena.radius=-1", "arena.radius: -1.0 is out of range; allowed: [0.1, 100.0]"),
        ("model.learning_rate=.inf", "model.learning_rate: expected a finite number"),
        ("repertoire.resolution=[50]", "repertoire.resolution: expected a list of 2 values, got 1"),
        ("loop=3", "loop: expected a mapping of LoopConfig settings"),
        ("nonsense=1", "nonsense: unknown key; allowed keys here: seed, world"),
        ("budget", "override 'budget': expected KEY=VALUE"),
    ],
)
def test_errors_name_the_key_and_what_is_allowed(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert message in str(err.value)


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("loop: [1, 2")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_config(bad)


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.yaml")) + [Path(default_config_path())], ids=lambda p: p.name)
def test_shipped_configs_are_valid(path):
    assert isinstance(load_config(path), Config)
