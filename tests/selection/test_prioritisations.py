"""The paper's prioritisations by name: what ``selection.priority`` sets, and what it refuses."""

from __future__ import annotations

import pytest

from rfqd_jax.config import ConfigError, SelectionConfig, config_from_dict, load_config
from rfqd_jax.config_help import describe_schema
from rfqd_jax.selection.constraints import SOFT_SAFETY_WEIGHT, safety_weight
from rfqd_jax.selection.prioritisations import CUSTOM, PRIORITISATIONS, Prioritisation
from rfqd_jax.selection.priorities import PriorityWeights
from rfqd_jax.train import default_config_path

PAPER = {
    "novelty": (0.0, 0.0, 1.0),
    "high_disagreement": (0.0, 1.0, 0.0),
    "low_disagreement": (0.0, -1.0, 0.0),
    "safety": (1.0, 0.0, 0.0),
    "safety_low_disagreement": (1.0, -1.0, 0.0),
}
"""(safety, disagreement, novelty) of each of the paper's prioritisations, written out."""


def _weights(selection: SelectionConfig) -> tuple[float, float, float]:
    return selection.safety_weight, selection.disagreement_weight, selection.novelty_weight


def test_the_registry_holds_the_papers_prioritisations():
    assert PRIORITISATIONS == {name: Prioritisation(*weights) for name, weights in PAPER.items()}
    assert CUSTOM not in PRIORITISATIONS
    assert Prioritisation(1.0, -1.0, 0.0).settings() == {"safety_weight": 1.0, "disagreement_weight": -1.0, "novelty_weight": 0.0}


@pytest.mark.parametrize("name", PAPER)
def test_each_name_sets_its_three_weights(name):
    by_name = load_config(overrides=[f"selection.priority={name}"])
    assert _weights(by_name.selection) == PAPER[name]
    assert all(type(w) is float for w in _weights(by_name.selection))
    safety, disagreement, novelty = PAPER[name]
    by_weights = load_config(
        overrides=[f"selection.safety_weight={safety}", f"selection.disagreement_weight={disagreement}", f"selection.novelty_weight={novelty}"]
    )
    assert by_name == by_weights  # the config holds the weights, not the name
    assert config_from_dict({"selection": {"priority": name}}) == by_name


def test_the_default_config_is_novelty_with_the_weights_it_always_had():
    assert _weights(SelectionConfig()) == (0.0, 0.0, 1.0) == PAPER["novelty"]
    assert load_config().selection == SelectionConfig()
    assert _weights(load_config(default_config_path()).selection) == (0.0, 0.0, 1.0)
    weights = PriorityWeights.from_config(load_config().selection)
    assert (float(weights.safety), float(weights.disagreement), float(weights.novelty)) == (0.0, 0.0, 1.0)


def test_custom_or_no_name_leaves_the_weights_to_their_keys():
    custom = load_config(overrides=[f"selection.priority={CUSTOM}", "selection.safety_weight=2", "selection.novelty_weight=-0.5"])
    plain = load_config(overrides=["selection.safety_weight=2", "selection.novelty_weight=-0.5"])
    assert custom == plain and _weights(plain.selection) == (2.0, 0.0, -0.5)


def test_a_weight_beside_the_name_must_be_the_names():
    same = load_config(overrides=["selection.priority=safety_low_disagreement", "selection.disagreement_weight=-1", "selection.novelty_weight=0"])
    assert _weights(same.selection) == (1.0, -1.0, 0.0)
    with pytest.raises(ConfigError) as err:
        load_config(overrides=["selection.priority=safety", "selection.novelty_weight=0.5"])
    message = str(err.value)
    assert message == (
        "selection.novelty_weight: 0.5 contradicts selection.priority=safety, whose novelty_weight is 0.0; "
        "allowed: 0.0 beside the name, or the weights without it"
    )
    with pytest.raises(ConfigError, match=r"^selection\.safety_weight: 0\.0 contradicts selection\.priority=safety_low_disagreement"):
        config_from_dict({"selection": {"priority": "safety_low_disagreement", "safety_weight": 0.0}})


def test_a_later_source_replaces_the_keys_a_name_stands_for(tmp_path):
    named = tmp_path / "named.yaml"
    named.write_text("selection:\n  priority: safety_low_disagreement\n")
    weights = tmp_path / "weights.yaml"
    weights.write_text("selection:\n  safety_weight: 0.5\n  novelty_weight: 2.0\n")
    assert _weights(load_config(named, ["selection.novelty_weight=0.5"]).selection) == (1.0, -1.0, 0.5)
    assert _weights(load_config(weights, ["selection.priority=low_disagreement"]).selection) == (0.0, -1.0, 0.0)
    assert _weights(load_config(named, [f"selection.priority={CUSTOM}"]).selection) == (1.0, -1.0, 0.0)


@pytest.mark.parametrize(
    "value, hint",
    [("safety_disagreement", " (did you mean safety_low_disagreement?)"), ("curiosity", ""), ("[1, 2]", ""), ("1.0", "")],
)
def test_an_unknown_name_is_one_line_naming_the_allowed_ones(value, hint):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[f"selection.priority={value}"])
    allowed = "novelty, high_disagreement, low_disagreement, safety, safety_low_disagreement, custom"
    assert str(err.value).endswith(f" is not allowed{hint}; allowed values: {allowed}")
    assert str(err.value).startswith("selection.priority: ") and "\n" not in str(err.value)


def test_a_misspelt_priority_key_names_the_key():
    with pytest.raises(ConfigError, match=r"^selection\.priorty: unknown key \(did you mean selection\.priority\?\); allowed keys here: priority, constraint,"):
        load_config(overrides=["selection.priorty=safety"])


def test_the_schema_description_lists_the_names():
    flat = " ".join(describe_schema().split())
    assert "selection: priority=custom (novelty|high_disagreement|low_disagreement|safety|safety_low_disagreement|custom), constraint=" in flat


@pytest.mark.parametrize(
    "constraint, configured, expected",
    [("soft", 0.0, SOFT_SAFETY_WEIGHT), ("soft", -1.0, -1.0), ("soft", 2.5, 2.5), ("none", 0.0, 0.0), ("gradient_contextual", 0.0, 0.0)],
)
def test_the_soft_constraint_adds_its_safety_term_only_where_the_weight_is_zero(constraint, configured, expected):
    assert SOFT_SAFETY_WEIGHT == 1.0
    assert safety_weight(constraint, configured) == expected
    config = load_config(overrides=[f"selection.constraint={constraint}", f"selection.safety_weight={configured}"])
    assert float(PriorityWeights.from_config(config.selection).safety) == expected
