"""Tests for mv_bench.training: the paper's encoder as robomimic parts, the batched
ensemble, ``mv-bench train`` (early stopping, seeding, errors) and the policy interface.

The training data is written here: 10 short MVDoor (multiview) episodes of a scripted
reach whose action is a function of the end-effector position, so a policy can learn
it and the loss has somewhere to go.
"""
import hashlib
import json
import os
import shutil
import subprocess
import sys
from collections import OrderedDict

import h5py
import numpy as np
import pytest
import robomimic.utils.obs_utils as ObsUtils
import torch
from robomimic.models.obs_nets import obs_encoder_factory  # conftest adapted robomimic: the wrapped one
from torch.func import vmap

from checkpoint_helpers import flat_tensors
from demo_helpers import write_reach_dataset
from mv_bench.training import encoder as E
from mv_bench.training.checkpoint import load_checkpoint
from mv_bench.training import ensemble as ENS
from mv_bench.training import first_layer as FL
from mv_bench.training import config as C
from mv_bench.training import data as D
from mv_bench.training import loop as L
from mv_bench.training import train as T
from mv_bench.training.policy import (
    CallablePolicy, CheckpointPolicy, as_policy, env_from_checkpoint, rollout)

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(REPO_ROOT, "configs", "bc_quick.json")
PAPER = os.path.join(REPO_ROOT, "configs", "bc_paper.json")
# the shared copy of the paper's first layer, where there is one (../shared/weights/README.md);
# the package ships its own (mv_bench.training.first_layer.PAPER_CONV1) and never reads this
SHARED_CONV1 = os.path.normpath(os.path.join(REPO_ROOT, "..", "shared", "weights", "resnet_conv1_caffe.npy"))
DEMOS, STEPS = 10, 20
SHAPES = OrderedDict([("basecam_depth", [1, 48, 64]), ("basecam_image", [3, 48, 64]),
                      ("robot0_base_to_eef_pos", [3]), ("robot0_base_to_eef_quat", [4]),
                      ("robot0_gripper_qpos_history", [6])])


# --------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def door_dataset(tmp_path_factory):
    """10 MVDoor multiview demos of 20 steps: a proportional reach to a base-frame point,
    the gripper closing below 40 cm."""
    path = str(tmp_path_factory.mktemp("data") / "door.hdf5")
    return write_reach_dataset(path, DEMOS, STEPS, counts=[DEMOS],
                               gripper=lambda obs, target: 1.0 if obs["robot0_base_to_eef_pos"][2] < 0.4 else -1.0)


@pytest.fixture(scope="module")
def conv1_npy():
    """The paper's first layer as a plain .npy file: the package's copy."""
    return FL.PAPER_CONV1


@pytest.fixture(scope="module")
def trained(door_dataset, tmp_path_factory):
    """bc_quick as a 2-member ensemble (the dataset's 10_demos_train / 10_demos_valid)."""
    out = str(tmp_path_factory.mktemp("run") / "quick")
    assert T.main(["--config", QUICK, "--dataset", door_dataset, "--ensemble", "2", "--seed", "0",
                   "--output", out, "--device", "cpu"]) == 0
    return out


def quick_config(members=2):
    config = C.load_config(QUICK, members)
    ObsUtils.initialize_obs_utils_with_config(config)
    return config


def make_ensemble(members, seed=0):
    from robomimic.algo import algo_factory

    config = quick_config(members)
    with config.values_unlocked():
        config.train.seed = seed
    return algo_factory("bc_ensemble", config, obs_key_shapes=SHAPES, ac_dim=7, device=torch.device("cpu"))


def random_obs(batch, lead=(), seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = {}
    for k, shape in SHAPES.items():
        x = torch.rand(*lead, batch, *shape, generator=g)
        obs[k] = x if len(shape) == 3 else 2 * x - 1  # images in [0, 1], proprio in [-1, 1]
    return obs


# --------------------------------------------------------------------------------------
# encoder
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("row,col", [(0, 0), (0, 28), (20, 0), (20, 28), (7, 11), (10, 14)])
def test_soft_argmax_of_one_bright_pixel_is_its_position(row, col):
    h, w = 21, 29
    pool = E.MVSpatialSoftArgmax((2, h, w), learnable_temperature=False)
    maps = torch.zeros(1, 2, h, w)
    maps[0, 0, row, col] = 40.0                       # channel 0: the pixel under test
    maps[0, 1, h - 1 - row, w - 1 - col] = 40.0       # channel 1: its mirror image
    kp = pool(maps)
    assert kp.shape == (1, 2, 2)
    expected = torch.tensor([-1 + 2 * col / (w - 1), -1 + 2 * row / (h - 1)])  # (x along width, y down)
    torch.testing.assert_close(kp[0, 0], expected, atol=1e-4, rtol=0)
    torch.testing.assert_close(kp[0, 1], -expected, atol=1e-4, rtol=0)
    assert kp.abs().max() <= 1.0
    # a flat map has its keypoint at the centre
    assert pool(torch.zeros(1, 2, h, w)).abs().max() < 1e-6


def test_backbone_and_core_shapes_and_early_fusion():
    conv = E.MVPaperConv(input_channel=4)
    assert conv.output_shape([4, 48, 64]) == [32, 19, 27]
    assert conv(torch.rand(2, 4, 48, 64)).shape == (2, 32, 19, 27)
    core = E.MVRGBDCore((3, 48, 64), fuse_key="basecam_depth")
    assert core.output_shape() == [64] and core.net_input_shape == (4, 48, 64)
    assert isinstance(core.backbone, E.MVPaperConv) and core.backbone.conv1.in_channels == 4

    config = quick_config()
    kwargs = ObsUtils.obs_encoder_kwargs_from_config(config.observation.encoder)
    enc = obs_encoder_factory(SHAPES, encoder_kwargs=kwargs)
    assert isinstance(enc, E.FusedObservationEncoder)
    assert enc.output_shape() == [64 + 3 + 4 + 6]        # 32 keypoints (x, y) + proprio
    assert enc.obs_nets["basecam_depth"] is None
    obs = random_obs(3)
    feats = enc(obs)
    assert feats.shape == (3, 77)
    keypoints = enc.obs_nets["basecam_image"](torch.cat([obs["basecam_image"], obs["basecam_depth"]], dim=1))
    torch.testing.assert_close(feats[:, :64], keypoints)  # no ReLU on the keypoints
    assert (keypoints < 0).any() and keypoints.abs().max() <= 1
    changed = dict(obs, basecam_depth=torch.rand(3, 1, 48, 64))
    assert not torch.allclose(enc(changed)[:, :64], feats[:, :64])  # depth reaches the CNN


def test_pretrained_init_applies_the_scalings(tmp_path, conv1_npy):
    weights = np.load(conv1_npy)
    assert weights.shape == (64, 3, 7, 7)
    rgbd = E.MVPaperConv(4, init=conv1_npy).conv1.weight.detach().numpy()
    np.testing.assert_allclose(rgbd[:, :3], 0.75 * weights, rtol=1e-6)
    np.testing.assert_allclose(rgbd[:, 3], 0.25 * weights[:, 0], rtol=1e-6)
    rgb = E.MVPaperConv(3, init=conv1_npy).conv1.weight.detach().numpy()
    np.testing.assert_allclose(rgb, 0.75 * weights, rtol=1e-6)
    np.testing.assert_allclose(E.MVPaperConv(1, init=conv1_npy).conv1.weight.detach().numpy()[:, 0],
                               0.25 * weights[:, 0], rtol=1e-6)
    # a .pth state dict is the same source
    pth = str(tmp_path / "conv1.pth")
    torch.save({"conv1.weight": torch.from_numpy(weights)}, pth)
    np.testing.assert_allclose(E.MVPaperConv(4, init=pth).conv1.weight.detach().numpy(), rgbd)
    # orthogonal: no pretrained weights, orthonormal filter rows
    ortho = E.MVPaperConv(4, init="orthogonal").conv1.weight.detach().reshape(64, -1)
    torch.testing.assert_close(ortho @ ortho.T, torch.eye(64), atol=1e-4, rtol=0)
    # the re-initialiser keeps the pretrained layer, re-draws the others
    conv = E.MVPaperConv(4, init=conv1_npy)
    before = conv.conv2.weight.detach().clone()
    E.orthogonal_init_(conv, generator=torch.Generator().manual_seed(3))
    np.testing.assert_allclose(conv.conv1.weight.detach().numpy(), rgbd)
    assert not torch.equal(conv.conv2.weight, before)
    # bad sources: one-line errors; a checkpoint load does not read the source
    np.save(tmp_path / "bad.npy", weights[:, :2])
    for bad in (str(tmp_path / "bad.npy"), str(tmp_path / "missing.npy"), str(tmp_path / "conv1.txt")):
        with pytest.raises(FL.InitSourceError) as err:
            E.MVPaperConv(4, init=bad)
        assert "\n" not in str(err.value)
    with E.skip_pretrained_init():
        E.MVPaperConv(4, init=str(tmp_path / "missing.npy"))


def test_the_paper_config_initialises_from_the_shipped_first_layer(door_dataset, tmp_path):
    # the package's copy, checked by its digest (and the same bytes as the shared copy, where there is one)
    assert hashlib.sha256(open(FL.PAPER_CONV1, "rb").read()).hexdigest() == FL.PAPER_CONV1_SHA256
    if os.path.exists(SHARED_CONV1):
        assert open(SHARED_CONV1, "rb").read() == open(FL.PAPER_CONV1, "rb").read()
    # bc_paper names it by name, not by a path outside the package
    config = C.load_config(PAPER, 1)
    backbone = dict(config.observation.encoder.rgb.core_kwargs.backbone_kwargs)
    assert backbone["init"] == "paper"
    weights = np.load(FL.PAPER_CONV1)
    rgbd = E.MVPaperConv(4, **backbone).conv1.weight.detach().numpy()
    np.testing.assert_array_equal(rgbd[:, :3], (weights * np.float32(0.75)))
    np.testing.assert_array_equal(rgbd[:, 3], (weights[:, 0] * np.float32(0.25)))
    # and it trains (one epoch here) with nothing but the package
    short = tmp_path / "bc_paper_1epoch.json"
    with open(PAPER) as f:
        spec = json.load(f)
    spec["train"]["num_epochs"] = 1
    short.write_text(json.dumps(spec))
    out = str(tmp_path / "paper")
    assert T.main(["--config", str(short), "--dataset", door_dataset, "--demos", str(DEMOS), "--ensemble", "1",
                   "--seed", "0", "--output", out, "--device", "cpu"]) == 0
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["observation"]["encoder"]["rgb"]["core_kwargs"]["backbone_kwargs"]["init"] == "paper"


def test_a_damaged_shipped_layer_or_uncached_torchvision_weights_are_one_line_errors(tmp_path, monkeypatch):
    damaged = tmp_path / "conv1.npy"
    weights = np.load(FL.PAPER_CONV1)
    weights[0, 0, 0, 0] += 1
    np.save(damaged, weights)
    monkeypatch.setattr(FL, "PAPER_CONV1", str(damaged))
    with pytest.raises(FL.InitSourceError, match="not the paper's") as err:
        FL.load_conv1("paper")
    assert "\n" not in str(err.value)
    # torchvision's weights only from torch's cache: an empty hub folder means no download, a clear error
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    with pytest.raises(FL.InitSourceError, match="does not download at run time") as err:
        FL.load_conv1("torchvision:resnet18")
    assert "\n" not in str(err.value) and "init 'paper'" in str(err.value)


def test_ensemble_conv_vmap_rule_matches_per_member_convolutions():
    n = 3
    x = torch.randn(n, 5, 4, 20, 24)
    w = torch.randn(n, 8, 4, 7, 7, requires_grad=True)
    b = torch.randn(n, 8, requires_grad=True)
    ours = vmap(lambda x, w, b: E.EnsembleConvReLU.apply(x, w, b, 2))(x, w, b)
    ref = torch.stack([torch.relu(torch.nn.functional.conv2d(x[i], w[i], b[i], stride=2)) for i in range(n)])
    torch.testing.assert_close(ours, ref, atol=1e-4, rtol=1e-4)
    g_ours = torch.autograd.grad((ours ** 2).sum(), (w, b))
    g_ref = torch.autograd.grad((ref ** 2).sum(), (w, b))
    for a, r in zip(g_ours, g_ref):
        torch.testing.assert_close(a, r, atol=1e-3, rtol=1e-4)
    # shared input (validation, rollouts): the same x for every member
    shared = vmap(lambda w, b: E.EnsembleConvReLU.apply(x[0], w, b, 2))(w, b)
    torch.testing.assert_close(shared[1], torch.relu(torch.nn.functional.conv2d(x[0], w[1], b[1], stride=2)),
                               atol=1e-4, rtol=1e-4)
    # the unbatched path's backward
    args = (torch.randn(2, 2, 9, 9, dtype=torch.double, requires_grad=True),
            torch.randn(3, 2, 3, 3, dtype=torch.double, requires_grad=True),
            torch.randn(3, dtype=torch.double, requires_grad=True))
    assert torch.autograd.gradcheck(lambda x, w, b: E.EnsembleConvReLU.apply(x, w, b, 2), args)


# --------------------------------------------------------------------------------------
# ensemble
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("batching", ["vmap", "loop"])
def test_batched_ensemble_equals_its_members_and_keeps_them_independent(batching):
    from robomimic.algo import algo_factory

    algo = make_ensemble(3, seed=0)
    actor = algo.nets["policy"]
    actor.batching = batching
    algo.set_eval()
    # every member is a robomimic ActorNetwork with its own weights
    config = quick_config(1)
    members = []
    for m in range(3):
        with E.skip_pretrained_init():
            plain = algo_factory("bc", config, obs_key_shapes=SHAPES, ac_dim=7, device=torch.device("cpu"))
        plain.nets["policy"].load_state_dict(actor.member_state_dict(m))
        members.append(plain.nets["policy"].eval())
    obs = random_obs(4)
    shared = actor(obs, shared=True)
    own = random_obs(4, lead=(3,), seed=1)
    separate = actor(own, shared=False)
    for m, net in enumerate(members):
        torch.testing.assert_close(shared[m], net(obs), atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(separate[m], net({k: v[m] for k, v in own.items()}), atol=1e-5, rtol=1e-4)
    assert not torch.allclose(shared[0], shared[1])  # own initialisations
    torch.testing.assert_close(algo.get_action(obs), shared.mean(dim=0))
    # member 0's loss moves only member 0's parameters
    algo.set_train()
    actor.zero_grad()
    actor(own, shared=False)[0].square().sum().backward()
    for name, p in actor.named_parameters():
        if p.grad is not None:
            assert p.grad[1:].abs().max() == 0, name
    assert any(p.grad is not None and p.grad[0].abs().max() > 0 for p in actor.parameters())


def test_ensemble_batching_modes_give_the_same_training_step():
    """vmap and the member loop: same outputs, same gradients, so the same trained model."""
    actor = make_ensemble(3, seed=2).nets["policy"]
    own = random_obs(5, lead=(3,), seed=3)
    target = torch.rand(3, 5, 7)
    assert actor.batching == "auto" and actor.resolved_batching() == "loop"  # on the CPU
    results = {}
    for mode in ("vmap", "loop"):
        actor.batching = mode
        actor.zero_grad()
        out = actor(own, shared=False)
        (out - target).square().sum().backward()
        results[mode] = (out.detach(), {n: p.grad.clone() for n, p in actor.named_parameters() if p.grad is not None})
    (out_v, grads_v), (out_l, grads_l) = results["vmap"], results["loop"]
    torch.testing.assert_close(out_v, out_l, atol=1e-5, rtol=1e-4)
    assert grads_v.keys() == grads_l.keys() and len(grads_v) == len(list(actor.parameters()))
    for name in grads_v:
        torch.testing.assert_close(grads_v[name], grads_l[name], atol=1e-4, rtol=1e-3, msg=name)
    with pytest.raises(ValueError, match="batching must be one of"):
        ENS.EnsembleActor([torch.nn.Linear(2, 2)] * 2, batching="grouped")


def test_seed_fixes_initialisation_shuffles_and_resampled_demos(door_dataset):
    a, b, c = make_ensemble(2, seed=5), make_ensemble(2, seed=5), make_ensemble(2, seed=6)
    sa, sb, sc = (x.nets["policy"].state_dict() for x in (a, b, c))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa if sa[k].is_floating_point() and sa[k].numel() > 2)
    data = {"obs": {k: torch.zeros(100, 1) for k in SHAPES}, "actions": torch.zeros(100, 7)}
    mods = {k: "low_dim" for k in SHAPES}
    idx_a = L.EnsembleTrainer(a, data, None, 10, seed=5, modalities=mods).epoch_indices()
    idx_b = L.EnsembleTrainer(b, data, None, 10, seed=5, modalities=mods).epoch_indices()
    idx_c = L.EnsembleTrainer(c, data, None, 10, seed=6, modalities=mods).epoch_indices()
    assert idx_a.shape == (10, 2, 10)
    assert torch.equal(idx_a, idx_b) and not torch.equal(idx_a, idx_c)
    assert not torch.equal(idx_a[:, 0], idx_a[:, 1])  # each member its own shuffle
    config = quick_config()
    picks = [D.select_demos(door_dataset, config, 6, True, seed) for seed in range(4)]
    assert picks[0] == D.select_demos(door_dataset, config, 6, True, 0)
    assert len({tuple(sorted(p[0])) for p in picks}) > 1
    assert all(len(p[0]) + len(p[1]) == 6 and not set(p[0]) & set(p[1]) for p in picks)
    train, valid, _ = D.select_demos(door_dataset, config, None, False, 123)  # the filter keys
    assert (len(train), len(valid)) == (8, 2)


def test_the_learning_rate_follows_the_configs_epoch_schedule(tmp_path):
    from robomimic.algo import algo_factory

    config = quick_config(2)
    with config.values_unlocked():
        config.algo.optim_params.policy.learning_rate.epoch_schedule = [2, 4]
        config.algo.optim_params.policy.learning_rate.decay_factor = 0.5
    algo = algo_factory("bc_ensemble", config, obs_key_shapes=SHAPES, ac_dim=7, device=torch.device("cpu"))
    data = {"obs": {k: torch.zeros(20, 1) for k in SHAPES}, "actions": torch.zeros(20, 7)}
    trainer = L.EnsembleTrainer(algo, data, None, 10, seed=0, modalities={k: "low_dim" for k in SHAPES})
    trainer.step = lambda idx: 0.0  # the schedule only, no network pass
    seen = []
    for epoch in range(1, 7):
        trainer.train_epoch(epoch)
        seen.append(trainer.optimizer.param_groups[0]["lr"])
    # robomimic steps its MultiStepLR at the end of each epoch: epochs 3-4 at half, 5- at a quarter
    assert seen == pytest.approx([1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4, 2.5e-4])
    spec = json.load(open(QUICK))
    spec["algo"]["optim_params"]["policy"]["learning_rate"].update(epoch_schedule=[3], decay_factor=0.0)
    (tmp_path / "bad.json").write_text(json.dumps(spec))
    with pytest.raises(C.TrainError, match="decay_factor"):
        C.load_config(str(tmp_path / "bad.json"), 1)


# --------------------------------------------------------------------------------------
# early stopping
# --------------------------------------------------------------------------------------
class Counter(torch.nn.Module):
    """A stand-in for an EnsembleActor: one stacked parameter per member."""

    def __init__(self, members):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(members, 2))


def synthetic_curve(best_epoch, epochs=200):
    """Falls to its minimum at best_epoch, then rises (with wiggles that never get back down)."""
    e = np.arange(epochs + 1, dtype=float)
    return np.where(e <= best_epoch, 1.0 / (1 + e), 1.0 / (1 + best_epoch) + 0.01 * (e - best_epoch)
                    + 0.005 * np.sin(e))


@pytest.mark.parametrize("best_epochs", [[12], [12, 40, 7]])
def test_early_stopping_stops_patience_epochs_after_the_best_and_keeps_best_weights(best_epochs):
    members = len(best_epochs)
    curves = np.stack([synthetic_curve(b) for b in best_epochs])
    model = Counter(members)

    def train_epoch(epoch):
        with torch.no_grad():
            model.w.fill_(float(epoch))  # the "weights" after epoch k are k
        return 0.0

    def validate(epoch):
        return {"member_losses": curves[:, epoch]}

    result = L.fit(train_epoch, validate, L.BestWeights(model), max_epochs=200, patience=30, members=members)
    assert result["stopped_early"]
    assert result["epochs"] == max(best_epochs) + 30
    assert result["best_epochs"] == best_epochs
    torch.testing.assert_close(model.w[:, 0], torch.tensor(best_epochs, dtype=torch.float32))
    # the stopping rule on its own: a flat curve counts as no improvement
    stop = L.EarlyStopping(patience=3)
    for epoch, loss in enumerate([1.0, 0.5, 0.5, 0.5], start=1):
        stop.update(epoch, loss)
        assert not stop.done
    stop.update(5, 0.5)
    assert stop.done and stop.best_epoch.tolist() == [2]


def test_max_epochs_bounds_training():
    model = Counter(1)
    result = L.fit(lambda e: 0.0, lambda e: {"member_losses": np.array([1.0 / e])}, L.BestWeights(model),
                   max_epochs=7, patience=30, members=1)
    assert result["epochs"] == 7 and not result["stopped_early"] and result["best_epochs"] == [7]


def test_keep_best_off_trains_every_epoch_and_ends_with_the_last_weights():
    """With keep_best False the curve that would stop training at epoch 12 + 30 does not:
    all max_epochs run, the weights are the last epoch's, the best epoch is still reported."""
    curve = synthetic_curve(12)
    model = Counter(1)

    def train_epoch(epoch):
        with torch.no_grad():
            model.w.fill_(float(epoch))
        return 0.0

    result = L.fit(train_epoch, lambda e: {"member_losses": curve[e:e + 1]}, L.BestWeights(model), max_epochs=60,
                   patience=30, members=1, keep_best=False)
    assert result["epochs"] == 60 and not result["stopped_early"] and result["weights"] == "last"
    assert result["best_epochs"] == [12]
    torch.testing.assert_close(model.w[:, 0], torch.tensor([60.0]))


# --------------------------------------------------------------------------------------
# mv-bench train, checkpoints, rollouts
# --------------------------------------------------------------------------------------
class Killed(Exception):
    """Raised by a training's log to stop it as a kill would."""


def kill_after_epoch_2(run, out):
    """Run ``run(out, log=...)`` and stop it once epoch 2 is logged (its state saved)."""
    def killed_after_epoch_2(message):
        if message.startswith("epoch    2"):
            raise Killed

    with pytest.raises(Killed):
        run(out, log=killed_after_epoch_2)


def test_an_interrupted_run_resumes_to_the_weights_of_an_uninterrupted_one(door_dataset, tmp_path, capsys):
    with open(QUICK) as f:
        spec = json.load(f)
    spec["train"]["num_epochs"] = 4
    config_path = tmp_path / "bc_4_epochs.json"
    config_path.write_text(json.dumps(spec))
    quiet = lambda *a: None  # noqa: E731

    def run(out, **kw):
        return T.train(C.load_config(str(config_path), 2), door_dataset, str(out), 0, device="cpu", **kw)

    full = run(tmp_path / "full", log=quiet)

    cut = tmp_path / "cut"
    kill_after_epoch_2(run, cut)
    assert (cut / "resume.pth").exists() and not (cut / "model_best.pth").exists()
    cli = ["--config", str(config_path), "--dataset", door_dataset, "--ensemble", "2", "--seed", "0",
           "--output", str(cut), "--device", "cpu"]
    capsys.readouterr()
    assert T.main(cli) == 2  # an unfinished run is not overwritten by accident
    err = capsys.readouterr().err
    assert "holds an unfinished run (resume.pth): pass --resume" in err and len(err.strip().splitlines()) == 1
    assert T.main(cli + ["--resume"]) == 0
    assert "resumed after epoch 2" in capsys.readouterr().out
    with open(cut / "summary.json") as f:
        resumed = json.load(f)
    assert resumed["resumed_after_epoch"] == 2 and not (cut / "resume.pth").exists()
    for key in ("epochs", "best_epochs", "best_valid_losses", "valid_loss", "last_train_loss"):
        assert resumed[key] == full[key], key
    a, b = (flat_tensors(load_checkpoint(str(d / "model_best.pth"))["model"]) for d in (cut, tmp_path / "full"))
    assert a and a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # bit for bit
    logs = [[json.loads(line) for line in open(d / "log.jsonl")] for d in (cut, tmp_path / "full")]
    assert [r["epoch"] for r in logs[0]] == [1, 2, 3, 4]
    assert [r["valid_member_losses"] for r in logs[0]] == [r["valid_member_losses"] for r in logs[1]]
    # a finished run is not redone
    mtime = os.stat(cut / "model_best.pth").st_mtime_ns
    assert T.main(cli + ["--resume"]) == 0 and "finished; nothing to do" in capsys.readouterr().out
    assert os.stat(cut / "model_best.pth").st_mtime_ns == mtime
    # a saved state of other settings is refused
    (cut / "resume.pth").write_bytes(b"not a state")
    assert T.main(cli + ["--resume"]) == 2 and "cannot read the saved training state" in capsys.readouterr().err


def test_snapshots_every_n_epochs_hold_that_epochs_weights_and_leave_training_unchanged(door_dataset, tmp_path):
    with open(QUICK) as f:
        spec = json.load(f)
    spec["train"]["num_epochs"] = 3
    spec["experiment"]["save"]["on_best_validation"] = False
    quiet = lambda *a: None  # noqa: E731
    runs = {}
    for every in (None, 2):
        spec["experiment"]["save"]["every_n_epochs"] = every
        path = tmp_path / f"every_{every}.json"
        path.write_text(json.dumps(spec))
        out = tmp_path / f"out_{every}"
        T.train(C.load_config(str(path), 1), door_dataset, str(out), 0, device="cpu", log=quiet)
        runs[every] = out
    assert sorted(p.name for p in runs[2].glob("model_epoch_*.pth")) == ["model_epoch_2.pth"]
    assert not list(runs[None].glob("model_epoch_*.pth"))
    final = [flat_tensors(load_checkpoint(str(runs[e] / "model_best.pth"))["model"]) for e in (None, 2)]
    assert final[0].keys() == final[1].keys() and all(torch.equal(final[0][k], final[1][k]) for k in final[0])
    snap = load_checkpoint(str(runs[2] / "model_epoch_2.pth"))
    assert snap["algo_name"] == "bc" and snap["mv_bench"]["snapshot_epoch"] == 2
    weights = flat_tensors(snap["model"])
    assert weights.keys() == final[1].keys() and any(not torch.equal(weights[k], final[1][k]) for k in weights)
    assert CheckpointPolicy(str(runs[2] / "model_epoch_2.pth")).ckpt["mv_bench"]["snapshot_epoch"] == 2


def dataset_observations(dataset, demo="demo_0", steps=range(0, 20, 4)):
    """Raw observations (env layout) of some steps of one demo."""
    with h5py.File(dataset, "r") as f:
        obs = f[f"data/{demo}/obs"]
        return [{k: obs[k][t] for k in SHAPES} for t in steps]


def test_a_snapshot_ensemble_is_the_mean_of_its_epochs_and_survives_a_kill(door_dataset, tmp_path, capsys):
    with open(QUICK) as f:
        spec = json.load(f)
    spec["train"]["num_epochs"] = 3
    spec["experiment"]["save"].update(on_best_validation=False, every_n_epochs=1)
    config_path = tmp_path / "bc_3_epochs_last.json"
    config_path.write_text(json.dumps(spec))
    quiet = lambda *a: None  # noqa: E731

    def run(out, **kw):
        return T.train(C.load_config(str(config_path), 2), door_dataset, str(out), 0, device="cpu",
                       snapshot_ensemble=[3, 1], **kw)

    full = tmp_path / "full"
    summary = run(full, log=quiet)
    assert summary["weights"] == "snapshot_mean" and summary["snapshot_ensemble"] == [1, 3]
    assert summary["members"] == 2 and summary["policy_members"] == 4
    ckpt = load_checkpoint(str(full / "model_best.pth"))
    assert ckpt["algo_name"] == "bc_ensemble" and json.loads(ckpt["config"])["algo"]["ensemble"]["n"] == 4
    # the policy's action is the mean of the two epochs' two-member snapshots, 4 members in all
    obs = dataset_observations(door_dataset)
    policy = CheckpointPolicy(str(full / "model_best.pth"), device="cpu")
    snapshots = [CheckpointPolicy(str(full / f"model_epoch_{e}.pth"), device="cpu") for e in (1, 3)]
    mean = np.mean([s.act_batch(obs) for s in snapshots], axis=0)
    assert np.allclose(policy.act_batch(obs), mean, atol=1e-6)
    assert not np.allclose(snapshots[0].act_batch(obs), snapshots[1].act_batch(obs), atol=1e-3)
    assert policy.rollout_policy.last_member_actions.shape[0] == 4

    cut = tmp_path / "cut"
    kill_after_epoch_2(run, cut)
    cli = ["--config", str(config_path), "--dataset", door_dataset, "--ensemble", "2", "--seed", "0",
           "--output", str(cut), "--device", "cpu", "--snapshot-ensemble", "1,3", "--resume"]
    assert T.main(cli) == 0 and "resumed after epoch 2" in capsys.readouterr().out
    a, b = (flat_tensors(load_checkpoint(str(d / "model_best.pth"))["model"]) for d in (cut, full))
    assert a and a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # epoch 1's weights survived
    # the same folder asked for other epochs is another run, not the finished one
    assert T.main(cli[:-3] + ["--snapshot-ensemble", "2,3", "--resume"]) == 0
    assert "nothing to do" not in capsys.readouterr().out


@pytest.mark.parametrize("epochs, keep_best, needle", [
    ([4], False, "epoch 4 is after the run's last"),
    ([2, 2], False, "distinct positive integers"),
    ([0, 3], False, "distinct positive integers"),
    ([2, 3], True, "on_best_validation false"),
])
def test_a_snapshot_ensemble_the_run_cannot_make_is_a_one_line_error(door_dataset, tmp_path, capsys, epochs,
                                                                       keep_best, needle):
    with open(QUICK) as f:
        spec = json.load(f)
    spec["train"]["num_epochs"] = 3
    spec["experiment"]["save"]["on_best_validation"] = keep_best
    config_path = tmp_path / "bc.json"
    config_path.write_text(json.dumps(spec))
    out = tmp_path / "out"
    err = one_line_error(capsys, ["--config", str(config_path), "--dataset", door_dataset, "--ensemble", "1",
                                  "--output", str(out), "--device", "cpu",
                                  "--snapshot-ensemble", ",".join(map(str, epochs))])
    assert needle in err and not out.exists()


def test_quick_training_lowers_the_loss_and_records_the_run(trained):
    with open(os.path.join(trained, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(trained, "log.jsonl")) as f:
        log = [json.loads(line) for line in f]
    assert len(log) == summary["epochs"] == 5
    assert summary["last_train_loss"] < 0.5 * summary["first_train_loss"]
    assert log[-1]["valid_loss"] < log[0]["valid_loss"]
    assert all(len(r["valid_member_losses"]) == 2 for r in log) and log[-1]["spread"] > 0
    with open(os.path.join(trained, "config.json")) as f:
        config = json.load(f)
    assert config["algo_name"] == "bc_ensemble" and config["algo"]["ensemble"] == {"n": 2, "batching": "auto"}
    assert config["observation"]["encoder"]["rgb"]["core_kwargs"]["backbone_kwargs"]["init"] == "orthogonal"
    ckpt = load_checkpoint(summary["checkpoint"], map_location="cpu")
    assert ckpt["algo_name"] == "bc_ensemble" and ckpt["env_metadata"]["env_name"] == "MVDoor"
    assert ckpt["mv_bench"]["best_epochs"] == summary["best_epochs"]


def test_checkpoint_rolls_out_in_mvdoor_through_the_policy_interface(trained):
    policy = as_policy(os.path.join(trained, "model_best.pth"))
    assert isinstance(policy, CheckpointPolicy) and policy.is_ensemble
    env = env_from_checkpoint(policy.ckpt, seed=0)
    assert type(env).__name__ == "MVDoor"
    result = rollout(policy, env, seed=100)
    assert result["steps"] == STEPS
    assert len(policy.spreads) == STEPS and 0 < max(policy.spreads) < 1
    members = policy.rollout_policy.last_member_actions
    assert members.shape == (2, 7)
    obs = env.reset(seed=101)
    np.testing.assert_allclose(policy(obs), policy.rollout_policy.last_member_actions.mean(axis=0), atol=1e-6)
    # a user's callable is a policy too
    calls = []
    result = rollout(CallablePolicy(lambda o: np.zeros(7), reset_fn=lambda: calls.append(1)), env, seed=0, horizon=3)
    assert result["steps"] == 3 and calls == [1]
    env.close()


def test_single_policy_is_a_plain_robomimic_bc_checkpoint_and_records_its_init(door_dataset, tmp_path, conv1_npy):
    conv1 = str(tmp_path / "conv1.npy")
    shutil.copy(conv1_npy, conv1)
    out = str(tmp_path / "single")
    assert T.main(["--config", QUICK, "--dataset", door_dataset, "--ensemble", "1", "--seed", "3",
                   "--output", out, "--init", conv1, "--device", "cpu"]) == 0
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["observation"]["encoder"]["rgb"]["core_kwargs"]["backbone_kwargs"]["init"] == conv1
    os.remove(conv1)  # the checkpoint holds the weights: loading must not need the source
    policy = CheckpointPolicy(os.path.join(out, "model_best.pth"))
    assert policy.ckpt["algo_name"] == "bc" and not policy.is_ensemble
    config = json.loads(policy.ckpt["config"])
    assert config["observation"]["encoder"]["rgb"]["core_kwargs"]["backbone_kwargs"]["init"] == conv1
    env = env_from_checkpoint(policy.ckpt, seed=0)
    policy.reset()
    action = policy(env.reset(seed=4))
    assert action.shape == (7,) and np.abs(action).max() <= 1
    env.close()


def test_a_damaged_foreign_or_other_task_checkpoint_is_a_one_line_refusal(trained, tmp_path):
    from mv_bench.training.policy import CheckpointError

    good = os.path.join(trained, "model_best.pth")
    cut = tmp_path / "cut.pth"
    cut.write_bytes(open(good, "rb").read()[:5000])  # a copy stopped half-way
    foreign = tmp_path / "foreign.pth"
    torch.save({"hello": torch.zeros(2)}, foreign)
    for bad in (cut, foreign):
        with pytest.raises(CheckpointError) as err:
            CheckpointPolicy(str(bad))
        assert str(bad) in str(err.value) and "not a readable robomimic checkpoint" in str(err.value)
        assert "\n" not in str(err.value)
    policy = CheckpointPolicy(good)
    policy.check_task("MVDoor")
    with pytest.raises(CheckpointError, match="trained on MVDoor; it cannot play MVLift"):
        policy.check_task("MVLift")
    # mv-bench eval refuses both before it builds an env
    for spec, task, message in ((str(cut), "door", "not a readable robomimic checkpoint"),
                                (good, "lift", "trained on MVDoor; it cannot play MVLift")):
        res = subprocess.run([sys.executable, "-m", "mv_bench.cli", "eval", "--policy", spec, "--task", task, "--view",
                              "multiview", "--results", str(tmp_path / "results"), "--quiet"],
                             cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr[-2000:]
        assert message in res.stderr
    assert not os.path.exists(tmp_path / "results" / "runs")  # no record of a refused evaluation
    # in another view than its training view it is scored, and the record says where it was trained
    from mv_bench.harness.score import score

    record = score(good, "door", "fixed", name="door_m", episodes=1, results=str(tmp_path / "results"), progress=False)
    assert record["train_view"] == "multiview" and record["eval_view"] == "fixed"


def run_launcher(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "mv_bench.robomimic_scripts", *args], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_ensemble_checkpoint_rolls_out_through_robomimic_run_trained_agent(trained, tmp_path):
    out = str(tmp_path / "rollouts.hdf5")
    res = run_launcher("run_trained_agent", "--agent", os.path.join(trained, "model_best.pth"), "--n_rollouts", "1",
                       "--horizon", "8", "--seed", "0", "--dataset_path", out)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Average Rollout Stats" in res.stdout
    with h5py.File(out, "r") as f:
        actions = f["data/demo_0/actions"][()]
    assert actions.shape == (8, 7) and np.abs(actions).max() <= 1


def test_bc_quick_trains_with_robomimic_train_and_rolls_out(door_dataset, tmp_path):
    config = json.load(open(QUICK))
    config["train"]["num_epochs"] = 2
    config["experiment"]["save"]["every_n_epochs"] = 2
    config["train"]["output_dir"] = str(tmp_path / "out")
    path = str(tmp_path / "quick2.json")
    json.dump(config, open(path, "w"))
    res = run_launcher("train", "--config", path, "--dataset", door_dataset)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    ckpts = sorted(str(p) for p in (tmp_path / "out").rglob("model_epoch_2*.pth"))
    assert ckpts, res.stdout[-2000:]
    policy = CheckpointPolicy(ckpts[0])
    assert not policy.is_ensemble and policy.ckpt["algo_name"] == "bc"
    env = env_from_checkpoint(policy.ckpt, seed=0)
    assert rollout(policy, env, seed=1, horizon=4)["steps"] == 4
    env.close()


# --------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------
def one_line_error(capsys, argv):
    code = T.main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("mv-bench train: error:") and "\n" not in err, err
    return err


@pytest.mark.parametrize("patch,needle", [
    ({"train": {"batch_sizee": 64}}, "train.batch_sizee"),
    ({"algo": {"rnn": {"enabled": False, "hiden_dim": 3}}}, "algo.rnn.hiden_dim"),
    ({"observation": {"encoder": {"rgb": {"core_kwargs": {"backbone_kwargs": {"inti": "orthogonal"}}}}}}, "inti"),
])
def test_unknown_config_key_is_a_one_line_error(door_dataset, tmp_path, capsys, patch, needle):
    config = json.load(open(QUICK))

    def merge(dst, src):
        for k, v in src.items():
            if isinstance(v, dict) and isinstance(dst.get(k), dict):
                merge(dst[k], v)
            else:
                dst[k] = v

    merge(config, patch)
    path = str(tmp_path / "bad.json")
    json.dump(config, open(path, "w"))
    err = one_line_error(capsys, ["--config", path, "--dataset", door_dataset, "--output", str(tmp_path / "o")])
    assert needle in err
    assert not os.path.exists(tmp_path / "o")


def test_a_dataset_that_is_not_hdf5_or_not_robomimic_is_a_one_line_error(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    err = one_line_error(capsys, ["--config", QUICK, "--dataset", str(notes), "--output", str(tmp_path / "o")])
    assert "is not an HDF5 file" in err
    empty = str(tmp_path / "empty.hdf5")
    with h5py.File(empty, "w") as f:
        f.create_group("other")
    err = one_line_error(capsys, ["--config", QUICK, "--dataset", empty, "--output", str(tmp_path / "o")])
    assert "has no 'data' group" in err
    err = one_line_error(capsys, ["--config", QUICK, "--dataset", str(tmp_path / "none.hdf5")])
    assert "does not exist" in err
    with pytest.raises(C.TrainError, match="not an HDF5 file"):  # the suites' train jobs call train() directly
        T.train(C.load_config(QUICK, 1), str(notes), str(tmp_path / "o"), seed=0)
    assert not os.path.exists(tmp_path / "o")


def test_dataset_missing_an_observation_key_is_a_one_line_error(door_dataset, tmp_path, capsys):
    path = str(tmp_path / "no_depth.hdf5")
    shutil.copy(door_dataset, path)
    with h5py.File(path, "a") as f:
        for demo in f["data"]:
            del f["data"][demo]["obs"]["basecam_depth"]
    err = one_line_error(capsys, ["--config", QUICK, "--dataset", path, "--output", str(tmp_path / "o")])
    assert "basecam_depth" in err
    err = one_line_error(capsys, ["--config", QUICK, "--dataset", door_dataset, "--demos", "25",
                                  "--output", str(tmp_path / "o")])
    assert "25_demos_train" in err
    err = one_line_error(capsys, ["--config", PAPER, "--dataset", door_dataset, "--init", str(tmp_path / "x.npy"),
                                  "--demos", "10", "--output", str(tmp_path / "o")])
    assert "x.npy" in err
