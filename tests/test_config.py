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
        ("model.seed_mapping=pmap", "model.seed_mapping: 'pmap' is not allowed (did you mean map?); allowed values: map, vmap"),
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


@pytest.mark.parametrize("written,value", [("1e3", 1000), ("2000.0", 2000), ("1.5e3", 1500), ("2E3", 2000), ("150", 150)])
def test_an_integer_key_takes_an_integral_float(written, value, tmp_path):
    config = load_config(overrides=[f"loop.budget={written}", f"model.hidden_sizes=[{written}, 8]"])
    assert config.loop.budget == value and type(config.loop.budget) is int
    assert config.model.hidden_sizes == (value, 8) and type(config.model.hidden_sizes[0]) is int
    path = tmp_path / "c.yaml"
    path.write_text(f"loop:\n  budget: {written}\n")  # YAML reads 1e3 as a string, 2000.0 as a float
    assert load_config(path).loop.budget == value


@pytest.mark.parametrize("written", ["1.5", "1e-3", "2.55e1", ".inf", "1e3x"])
def test_an_integer_key_refuses_a_fraction_or_a_non_number(written):
    with pytest.raises(ConfigError, match=r"loop\.budget: expected an integer \(e\.g\. 2000, 2000\.0 or 2e3\)"):
        load_config(overrides=[f"loop.budget={written}"])


def test_a_float_key_takes_exponent_notation_without_a_point():
    assert load_config(overrides=["model.learning_rate=1e-3"]).model.learning_rate == 1e-3
    assert load_config(overrides=["model.weight_decay=-0"]).model.weight_decay == 0.0


@pytest.mark.parametrize(
    "override,message",
    [
        ("loop.budjet=3", "loop.budjet: unknown key (did you mean loop.budget?); allowed keys here: algorithm, budget,"),
        ("lop.budget=3", "lop: unknown key (did you mean loop?); allowed keys here: seed, world,"),
        ("loop.hidden_sizes=[8]", "loop.hidden_sizes: unknown key (did you mean model.hidden_sizes?)"),
        ("selection.novelty_wieght=2", "selection.novelty_wieght: unknown key (did you mean selection.novelty_weight?)"),
        ("nonsense=1", "nonsense: unknown key; allowed keys here: seed, world"),
    ],
)
def test_an_unknown_key_names_the_closest_one(override, message):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_described_schema_lists_every_key_with_its_default():
    import dataclasses

    from rfqd_jax.config_help import describe_schema

    text = describe_schema()
    flat = " ".join(text.split())  # the wrapping aside
    for section in dataclasses.fields(Config):
        value = getattr(Config(), section.name)
        if not dataclasses.is_dataclass(value):
            assert f"{section.name}={value}" in flat
            continue
        assert f"  {section.name}: " in text
        for key in dataclasses.fields(value):
            assert f"{key.name}=" in flat, (section.name, key.name)
    assert "budget=10000," in flat and "log_every=100," in flat and "hidden_sizes=[500, 500]," in flat
    assert "algorithm=rf_qd (rf_qd|da_qd|naive_da_qd|vanilla_qd)," in flat and "refill_on_fallback=true," in flat
