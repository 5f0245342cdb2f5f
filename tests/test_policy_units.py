"""Policy building blocks against hand-computed cases: the Choice loss, the selection rules (the policy
and its ablations), chunk execution, the diffusion schedule, EMA, and that every modality reaches the
network."""

import numpy as np
import pytest
import torch

from policy_service.chunking import ActionChunker
from policy_service.choice import LOG_FLOOR, ChoiceHead, choice_loss, masked_mse, select
from policy_service.config import ChoiceConfig
from policy_service.dataset import moving_windows
from policy_service.diffusion.schedule import NoiseSchedule, squared_cosine_betas
from policy_service.diffusion.unet import ConditionalUnet1D
from policy_service.ema import EMA
from policy_service.network import PolicyNetwork
from tests.policy_helpers import tiny_config


def test_choice_loss_matches_a_hand_computed_case():
    # One sample, K=2 proposals of T=1 step, |A|=2; target (1, 1).
    proposals = torch.tensor([[[[1.0, 0.0]], [[0.0, 0.0]]]], requires_grad=True)
    scores = torch.tensor([[0.2, 0.4]], requires_grad=True)
    target = torch.tensor([[[1.0, 1.0]]])
    valid = torch.ones(1, 1, dtype=torch.bool)
    loss = choice_loss(proposals, scores, target, valid)
    # MSEs: (0 + 1) / 2 = 0.5 and (1 + 1) / 2 = 1.0; proposal 0 wins.
    assert loss.per_proposal.tolist() == [[0.5, 1.0]] and loss.winner.tolist() == [0]
    assert loss.action.item() == pytest.approx(0.5)
    assert loss.score.item() == pytest.approx(((0.2 - 0.5) ** 2 + (0.4 - 1.0) ** 2) / 2)  # 0.225
    assert loss.total.item() == pytest.approx(0.725)
    loss.total.backward()
    # Winner takes all: the loser gets no gradient; d/dp0 = 2 (p0 - target) / |A| = (0, -1).
    assert proposals.grad[0, 1].abs().sum() == 0
    assert proposals.grad[0, 0, 0].tolist() == pytest.approx([0.0, -1.0])
    # Scores regress the *detached* MSE: d/ds = 2 (s - mse) / K.
    assert scores.grad[0].tolist() == pytest.approx([-0.3, -0.6])


def test_log_mse_scores_regress_the_log_and_still_report_a_predicted_mse():
    proposals = torch.tensor([[[[1.0, 0.0]], [[0.0, 0.0]]]])
    target = torch.tensor([[[1.0, 1.0]]])
    valid = torch.ones(1, 1, dtype=torch.bool)
    raw = torch.log(torch.tensor([[0.5, 1.0]]) + LOG_FLOOR)  # exactly the logs of the two MSEs
    exact = choice_loss(proposals, raw, target, valid, log_scores=True, score_weight=0.01)
    assert exact.score.item() == pytest.approx(0.0, abs=1e-9) and exact.total.item() == pytest.approx(0.5)
    off = choice_loss(proposals, raw + 1.0, target, valid, log_scores=True, score_weight=0.01)
    assert off.score.item() == pytest.approx(1.0) and off.total.item() == pytest.approx(0.5 + 0.01)
    head = ChoiceHead(4, 1, 2, ChoiceConfig(num_proposals=2, hidden=8, score_target="log_mse"))
    feature = torch.randn(3, 4)
    _, scores = head(feature)
    assert torch.allclose(scores, head.scores(feature).exp() - LOG_FLOOR)  # selection reads a predicted MSE


def test_relaxed_wta_gives_the_losers_epsilon_and_padding_is_ignored():
    proposals = torch.tensor([[[[1.0, 0.0], [9.0, 9.0]], [[0.0, 0.0], [9.0, 9.0]]]])
    target = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]])
    valid = torch.tensor([[True, False]])  # the second step is padding: its error of 81 must not count
    assert masked_mse(proposals, target.unsqueeze(1), valid).tolist() == [[0.5, 1.0]]
    relaxed = choice_loss(proposals, torch.zeros(1, 2), target, valid, wta_epsilon=0.1)
    assert relaxed.action.item() == pytest.approx(0.9 * 0.5 + 0.1 * 1.0)


def test_selection_rules_of_the_policy_and_its_ablations():
    proposals = torch.arange(2 * 3 * 1 * 1, dtype=torch.float32).view(2, 3, 1, 1)  # [B=2, K=3, T=1, A=1]
    scores = torch.tensor([[0.5, 0.1, 0.9], [0.2, 0.3, 0.0]])
    chunk, index = select(proposals, scores, "score")
    assert index.tolist() == [1, 2] and chunk.flatten().tolist() == [1.0, 5.0]  # lowest predicted MSE
    chunk, index = select(proposals, scores, "mean")
    assert index.tolist() == [-1, -1] and chunk.flatten().tolist() == [1.0, 4.0]
    chunk, index = select(proposals, scores, "head", head=2)
    assert index.tolist() == [2, 2] and chunk.flatten().tolist() == [2.0, 5.0]
    with pytest.raises(ValueError, match="out of range"):
        select(proposals, scores, "head", head=3)
    picks = [select(proposals, scores, "random", generator=torch.Generator().manual_seed(s))[1] for s in range(30)]
    assert set(torch.cat(picks).tolist()) == {0, 1, 2}
    again = select(proposals, scores, "random", generator=torch.Generator().manual_seed(3))[1]
    assert again.tolist() == picks[3].tolist()  # seeded: reproducible
    chunk, index = select(proposals, scores, "random", generator=torch.Generator().manual_seed(3))
    assert chunk.flatten().tolist() == [proposals[r, i, 0, 0].item() for r, i in enumerate(index.tolist())]
    with pytest.raises(ValueError, match="unknown selection"):
        select(proposals, scores, "best")
    # Dead heads masked: the lowest score among the allowed proposals only.
    _, index = select(proposals, scores, "score", allowed=torch.tensor([True, False, True]))
    assert index.tolist() == [0, 2]


def test_heads_that_rarely_won_are_kept_out_of_the_selection_when_asked():
    head = ChoiceHead(4, 1, 1, ChoiceConfig(num_proposals=3, hidden=8, min_win_share=0.1))
    head.win_share.copy_(torch.tensor([0.55, 0.05, 0.4]))
    assert head.selectable().tolist() == [True, False, True]
    head.win_share.copy_(torch.tensor([0.0, 0.0, 0.0]))
    assert head.selectable() is None  # nothing would be left: every head stays selectable
    assert ChoiceHead(4, 1, 1, ChoiceConfig(num_proposals=3, hidden=8)).selectable() is None  # off by default


def test_chunks_execute_n_steps_then_predict_again():
    chunker = ActionChunker(horizon=4, execute_steps=2)
    made = []

    def predict():
        made.append(len(made))
        return np.arange(4, dtype=float)[:, None] + 10 * made[-1]

    assert [chunker.next(predict)[0] for _ in range(5)] == [0, 1, 10, 11, 20]
    assert chunker.predictions == 3
    chunker.reset()
    assert chunker.next(predict)[0] == 30


def test_temporal_ensembling_weights_the_oldest_chunk_most():
    chunker = ActionChunker(horizon=3, execute_steps=1, temporal_ensemble=1.0)
    chunks = iter([np.array([[0.0], [1.0], [2.0]]), np.array([[10.0], [11.0], [12.0]])])
    assert chunker.next(lambda: next(chunks))[0] == 0.0
    # Tick 1: the first chunk's step 1 (weight 1) and the second's step 0 (weight e^-1).
    w = np.exp(-1.0)
    assert chunker.next(lambda: next(chunks))[0] == pytest.approx((1.0 + w * 10.0) / (1 + w))


def test_squared_cosine_schedule_and_samplers_recover_a_known_sample():
    betas = squared_cosine_betas(100)
    assert betas.shape == (100,) and (betas > 0).all() and (betas <= 0.999).all() and (betas.diff() >= 0).all()
    schedule = NoiseSchedule(100)
    assert schedule.alphas_cumprod[-1] < 1e-3 < schedule.alphas_cumprod[0]
    assert [s for s, _ in schedule.timesteps("ddim", 10)] == list(range(90, -1, -10))
    assert len(schedule.timesteps("ddpm", 0)) == 100 and schedule.timesteps("ddpm", 0)[-1] == (0, -1)
    clean = torch.tensor([[0.3, -0.7, 0.5]])

    def oracle(x, step):  # the exact noise for ``clean``: every sampler must then land on it
        alpha_bar = schedule.alphas_cumprod[step]
        return (x - alpha_bar.sqrt() * clean) / (1 - alpha_bar).sqrt()

    for sampler in ("ddim", "ddpm"):
        x = torch.randn(1, 3, generator=torch.Generator().manual_seed(0))
        for step, previous in schedule.timesteps(sampler, 10):
            noise = oracle(x, step)
            x = schedule.ddim_step(x, noise, step, previous) if sampler == "ddim" else schedule.ddpm_step(x, noise, step)
        assert torch.allclose(x, clean, atol=1e-4), sampler


def test_unet_keeps_the_chunk_shape_and_refuses_an_odd_horizon():
    net = ConditionalUnet1D(action_dim=5, features=7, horizon=8, down_dims=[16, 32, 64], groups=4, step_dim=16)
    out = net(torch.randn(3, 8, 5), torch.tensor([0, 5, 99]), torch.randn(3, 7))
    assert out.shape == (3, 8, 5)
    with pytest.raises(ValueError, match="divisible"):
        ConditionalUnet1D(5, 7, horizon=6, down_dims=[16, 32, 64])


def test_ema_averages_in_a_copy_and_never_touches_the_training_weights():
    model = torch.nn.Linear(2, 1)
    ema = EMA(model, decay=0.5)
    start = model.weight.detach().clone()
    with torch.no_grad():
        model.weight.add_(1.0)
    trained = model.weight.detach().clone()
    ema.update(model)
    decay = min(0.5, 2 / 11)
    assert torch.allclose(ema.model.weight, decay * start + (1 - decay) * trained)
    assert torch.equal(model.weight, trained)  # the average never overwrites the training weights
    assert not ema.model.weight.requires_grad and ema.model.weight.data_ptr() != model.weight.data_ptr()


@pytest.mark.parametrize("policy", ["choice", "bc", "diffusion"])
def test_every_modality_the_config_names_reaches_the_network(policy):
    torch.manual_seed(0)
    config = tiny_config(policy, cameras={"head_rgb": "rgb", "head_depth": "depth"})
    network = PolicyNetwork(config, state_dim=29, action_dim=29).eval()
    rng = np.random.default_rng(0)
    observation = {"state": torch.from_numpy(rng.uniform(-1, 1, (1, 29)).astype(np.float32)),
                   "observation.images.head_rgb": torch.from_numpy(rng.integers(0, 256, (1, 80, 80, 3), dtype=np.uint8)),
                   "observation.images.head_depth": torch.from_numpy(rng.uniform(0.5, 2.0, (1, 80, 80)).astype(np.float32))}

    noisy, step = torch.randn(1, config.horizon, 29), torch.tensor([3])

    def output(inputs):
        if policy == "diffusion":  # the noise prediction (sampled chunks saturate in an untrained network)
            return network.head.net(noisy, step, network.encode(inputs))
        action = network.act(inputs)
        return action.proposals if action.proposals is not None else action.chunk

    base = output(observation)
    for key in observation:
        changed = dict(observation)
        changed[key] = observation[key].flip(-1) if key != "observation.images.head_rgb" else 255 - observation[key]
        assert not torch.allclose(output(changed), base), f"changing only {key} left the output unchanged"


def test_the_conv_trunk_keeps_a_fine_map_and_random_shift_moves_whole_images():
    from policy_service.encoders import ConvTrunk, random_shift

    trunk = ConvTrunk(3, [8, 8, 16, 16], [2, 2, 1, 1])
    assert trunk(torch.zeros(1, 3, 64, 64)).shape == (1, 16, 16, 16)  # 16x16 keypoint map at 64 px
    image = torch.zeros(4, 1, 9, 9)
    image[:, :, 4, 4] = 1.0
    shifted = random_shift(image, 2, torch.Generator().manual_seed(0))
    assert shifted.shape == image.shape and torch.all(shifted.sum(dim=(1, 2, 3)) == 1.0)  # moved, not blurred
    where = shifted[:, 0].flatten(1).argmax(dim=1)
    rows, cols = where // 9, where % 9
    assert torch.all((rows - 4).abs() <= 2) and torch.all((cols - 4).abs() <= 2) and len(set(where.tolist())) > 1


def test_augmentations_act_in_training_only_and_simulation_inputs_need_the_privileged_flag():
    config = tiny_config("bc", encoder={"state_noise": 0.5, "state_dropout": 0.5})
    network = PolicyNetwork(config, 3, 2)
    observation = {"state": torch.ones(8, 3)}
    network.eval()
    assert torch.equal(network.encode(observation), network.encode(observation))
    network.train()
    assert not torch.equal(network.encode(observation), network.encode(observation))
    with pytest.raises(ValueError, match="privileged"):
        tiny_config("bc", encoder={"state_keys": ["observation.state", "observation.scene.plate"]})
    assert tiny_config("bc", encoder={"state_keys": ["observation.scene.plate"], "privileged": True}).encoder.privileged
    with pytest.raises(ValueError, match="one stride a layer"):
        tiny_config("bc", encoder={"conv_channels": [8, 8], "conv_strides": [2]})


def test_relative_actions_are_learned_as_offsets_from_the_observed_joints_and_served_absolute():
    from policy_service.dataset import relative_chunks

    state = np.array([[0.0, 1.0], [0.5, 1.5], [1.0, 2.0]])
    action = np.array([[0.1, 1.1], [0.6, 1.6], [1.1, 2.1]])
    chunks = relative_chunks(state, action, horizon=2).reshape(3, 2, 2)
    assert np.allclose(chunks[0], [[0.1, 0.1], [0.6, 0.6]]) and np.allclose(chunks[2], [[0.1, 0.1], [0.1, 0.1]])
    config = tiny_config("bc", relative_actions=True)
    network = PolicyNetwork(config, 2, 2, relative_dim=2).eval()
    observation = {"state": torch.tensor([[10.0, -10.0]])}
    absolute = network.act(observation).chunk
    offsets = network.action_normalizer.unnormalize(network.head(network.encode(observation)))
    assert torch.allclose(absolute, offsets + torch.tensor([10.0, -10.0]))  # the offset is added back
    with pytest.raises(ValueError, match="relative_actions"):
        tiny_config("bc", relative_actions=True, encoder={"state_keys": ["observation.imu.orientation"]})


def test_the_joint_velocity_is_derived_the_same_way_in_training_and_in_serving():
    from policy_service.derived import VELOCITY_KEY, StateHistory, state_velocity

    states = np.array([[0.0, 1.0], [0.1, 1.0], [0.3, 0.9]], dtype=np.float32)
    offline = state_velocity(states, 20.0)
    history = StateHistory(20.0)
    online = [history.add({"observation.state": s})[VELOCITY_KEY] for s in states]
    assert np.allclose(offline, online) and np.allclose(offline[2], [4.0, -2.0]) and not offline[0].any()
    history.reset()
    assert not history.add({"observation.state": states[2]})[VELOCITY_KEY].any()  # a new episode starts still


class _Episodes:
    """What moving_windows reads of a sampler: its episodes' arrays and sources, and its length."""

    def __init__(self, *actions: np.ndarray, sources: tuple[dict, ...] = ()) -> None:
        sources = sources or tuple({} for _ in actions)
        self.episodes = [type("E", (), {"arrays": {"action": a}, "meta": type("M", (), {"source": source})()})()
                         for a, source in zip(actions, sources)]

    def __len__(self) -> int:
        return sum(len(e.arrays["action"]) for e in self.episodes)


def test_training_skips_the_still_start_and_can_repeat_the_first_windows():
    still_then_moving = np.concatenate([np.zeros((5, 1)), np.linspace(0.1, 1.0, 5)[:, None]])  # moves at step 5
    moving = np.linspace(0.0, 1.0, 4)[:, None]
    sampler = _Episodes(still_then_moving, moving)
    plain = moving_windows(sampler, tiny_config(execute_steps=2))
    assert plain.tolist() == [4, 5, 6, 7, 8, 9, 10, 11, 12, 13]  # from one window before the first move
    repeated = moving_windows(sampler, tiny_config(execute_steps=2, train={"start_windows": 2, "start_repeat": 3}))
    assert repeated.tolist() == [4, 4, 4, 5, 5, 5, 6, 7, 8, 9, 10, 10, 10, 11, 11, 11, 12, 13]
    everything = moving_windows(sampler, tiny_config(train={"idle_rad": None}))
    assert everything.tolist() == list(range(14))
    # An episode recorded from a takeover starts mid-task: its first windows are not the task's start.
    taken_over = _Episodes(still_then_moving, moving, sources=({}, {"takeover_s": 3.0}))
    repeated = moving_windows(taken_over, tiny_config(execute_steps=2, train={"start_windows": 2, "start_repeat": 3}))
    assert repeated.tolist() == [4, 4, 4, 5, 5, 5, 6, 7, 8, 9, 10, 11, 12, 13]
