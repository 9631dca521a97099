import pytest

from sami_ray.config import (
    Config,
    ConfigError,
    contrast_sampler,
    contrast_weight_rule,
    load_config,
    to_yaml,
    uses_encoder,
)


def test_defaults_are_the_reference_hyper_parameters():
    cfg = load_config()
    assert cfg.sac.gamma == 0.95 and cfg.sac.tau == 0.05 and cfg.sac.lr == 1e-3
    assert cfg.sac.hidden == (512, 512, 512)
    assert cfg.encoder.hidden == 128 and cfg.encoder.context_dim == 6 and cfg.encoder.momentum_tau == 0.05
    assert cfg.contrast.temperature == 0.1 and cfg.contrast.negative_ratio == 0.5
    assert cfg.algo.train_every == 128 and cfg.algo.gradient_steps == 16


@pytest.mark.parametrize(
    "override, fragment",
    [
        (["sac.gamma=1.5"], "sac.gamma=1.5 is out of range: allowed 0.0 < x <= 1.0"),
        (["sac.gamma=zero"], "sac.gamma: expected a number"),
        (["algo.total_env_steps=0"], "algo.total_env_steps=0 is out of range"),
        (["algo.method=ppo"], "choose one of sac, tesac, ccm, satesac, saccm"),
        (["bogus.field=1"], "unknown key bogus"),
        (["sac.bogus=1"], "unknown key sac.bogus: allowed keys are gamma"),
        (["sac.hidden=5"], "sac.hidden: expected a list of int"),
        (["env.family=Nope"], "env.family='Nope' is not allowed: choose one of"),
        (["log.progress=3"], "log.progress: expected true or false"),
        (["algo.seed"], "expected section.field=value"),
        (["replay.burn_in=10"], "must be a multiple of replay.state_stride"),
        (["algo.method=sac", "contrast.sampler=one"], "contrast.sampler needs the LSTM context encoder"),
    ],
)
def test_bad_values_are_one_line_errors_naming_the_field(override, fragment):
    with pytest.raises(ConfigError) as err:
        load_config(None, override)
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_yaml_round_trip_and_overrides(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("algo:\n  method: tesac\nsac:\n  hidden: [64, 64]\n")
    cfg = load_config(path, ["algo.seed=7", "sac.hidden=[32]"])
    assert cfg.algo.method == "tesac" and cfg.algo.seed == 7 and cfg.sac.hidden == (32,)
    again = tmp_path / "again.yaml"
    again.write_text(to_yaml(cfg))
    assert load_config(again) == cfg


def test_malformed_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("algo: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")


@pytest.mark.parametrize(
    "method, encoder, sampler, rule",
    [
        ("sac", False, "none", "return_gap"),
        ("tesac", True, "none", "return_gap"),
        ("ccm", True, "env_diff", "constant"),
        ("satesac", True, "one", "return_gap"),
        ("saccm", True, "half", "return_gap"),
        ("rnn_sac", True, "none", "return_gap"),
        ("pearl", True, "none", "return_gap"),
    ],
)
def test_a_method_is_a_combination_of_parts(method, encoder, sampler, rule):
    cfg = load_config(None, [f"algo.method={method}"])
    assert uses_encoder(cfg) is encoder
    assert contrast_sampler(cfg) == sampler
    assert contrast_weight_rule(cfg) == rule


def test_every_method_names_an_encoder_and_input_rows_that_exist():
    from sami_ray import config
    from sami_ray.algo.contexts import CONTEXTS
    from sami_ray.config_choices import ContextKind
    from sami_ray.inputs import INPUT_KINDS

    kinds = {parts.context for parts in config.METHOD_PARTS.values()}
    assert kinds == set(ContextKind) == set(CONTEXTS)  # every kind is used and has its class
    assert all(cls.kind is kind for kind, cls in CONTEXTS.items())
    assert all(parts.inputs in INPUT_KINDS for parts in config.METHOD_PARTS.values())
    pearl = load_config(None, ["algo.method=pearl", "pearl.latent_dim=7"])
    assert config.context_dim(pearl) == config.encoder_hidden(pearl) == 7  # z and its running sums
    with pytest.raises(ConfigError, match="contrast.sampler needs the LSTM context encoder"):
        load_config(None, ["algo.method=pearl", "contrast.sampler=one"])


def test_config_is_frozen():
    cfg = Config()
    with pytest.raises(Exception):
        cfg.sac.gamma = 0.5  # type: ignore[misc]


def test_base_files_are_overlaid_and_loops_are_refused(tmp_path):
    (tmp_path / "base.yaml").write_text("algo:\n  method: tesac\n  seed: 3\nsac:\n  hidden: [64]\n")
    (tmp_path / "child.yaml").write_text("base: base.yaml\nalgo:\n  method: satesac\n")
    cfg = load_config(tmp_path / "child.yaml")
    assert cfg.algo.method == "satesac" and cfg.algo.seed == 3 and cfg.sac.hidden == (64,)
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(ConfigError, match="loops back"):
        load_config(tmp_path / "a.yaml")


def test_every_allowed_choice_has_its_implementation():
    """Sampler and loss-form names live below the config (sami_ray.config_choices); their code above it."""
    from sami_ray import config
    from sami_ray.losses.contrastive import LOSS_FORMS
    from sami_ray.replay.samplers import CONTRAST_SAMPLERS
    from sami_ray.tasks import FAMILIES

    assert set(config.SAMPLERS) == {s.value for s in CONTRAST_SAMPLERS} | {"none"}  # none: no draw at all
    assert config.LOSS_FORMS == tuple(LOSS_FORMS)
    assert config.METHODS == tuple(config.METHOD_SAMPLER)
    for form in LOSS_FORMS:
        assert load_config(None, [f"contrast.form={form}"]).contrast.form == form
    for family in FAMILIES:
        assert load_config(None, [f"env.family={family}"]).env.family == family


def test_config_fields_and_task_features_share_one_range_check():
    from sami_ray.tasks.features import TaskError, mass_scale

    for value, words in ((float("nan"), "is not a finite number"), (0.0, "is out of range: allowed 0.0 < x <= 10.0")):
        with pytest.raises(TaskError, match=words):
            mass_scale().check_value(value)
    with pytest.raises(ConfigError, match="is not a finite number"):
        load_config(None, ["sac.gamma=.nan"])
    with pytest.raises(ConfigError, match=r"is out of range: allowed 0.0 < x <= 1.0"):
        load_config(None, ["sac.gamma=0.0"])


def test_learner_resources_are_name_amount_pairs_for_the_actor_and_its_trial_bundle():
    from sami_ray.config import learner_resources
    from sami_ray.runtime.trial import trial_bundles

    cfg = load_config(None, ["runtime.learner_resources=[GPU=1, learner=0.5]", "runtime.num_workers=2"])
    assert learner_resources(cfg) == {"GPU": 1.0, "learner": 0.5}
    bundles = trial_bundles(cfg.runtime.num_workers, {}, learner_resources(cfg))
    assert bundles[2] == {"CPU": 1.0, "GPU": 1.0, "learner": 0.5} and len(bundles) == 5
    assert "GPU" not in bundles[3] and "learner" not in bundles[0]
    # an experiment file's own learner bundle wins
    assert trial_bundles(2, {"learner": {"CPU": 2}}, learner_resources(cfg))[2] == {"CPU": 2}
    for bad in ("[CPU=1]", "[GPU]", "[GPU=0]", "[x=1, x=2]", "['a b=1']"):
        with pytest.raises(ConfigError, match="runtime.learner_resources"):
            load_config(None, [f"runtime.learner_resources={bad}"])


def test_a_local_run_refuses_resources_only_a_cluster_has(tmp_path, capsys):
    from sami_ray import cli

    assert (
        cli.main(
            [
                "train",
                "--dry-run",
                "--set",
                f"log.root={tmp_path}",
                "--set",
                "env.family=Pendulum",
                "--set",
                "runtime.learner_resources=[learner=1]",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runtime.learner_resources" in err[0] and "'learner'" in err[0]
    assert not any(tmp_path.iterdir())
