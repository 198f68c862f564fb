"""Baselines that rank the same proposals: model-based IDM + MOBIL, and two learned ones.

The NN classifier scores each proposal with an MLP over its features, target speed,
lateral choice and end point (cross-entropy against the label); the NN regressor predicts
the label's target speed and lateral choice from the window's keep-lane features and
speed grid. Both stand in for the paper's CMP-backbone heads, on the same inputs the cost
sees. IDM + MOBIL:

IDM (desired speed = the route's limit, 1.5 s headway, 2 m gap, 1.5 / 2.0 m/s^2) is rolled
for the 5 s horizon behind the leader in each lane (the nearest agent ahead whose lateral
offset in the AV frame is within 1.8 m of the lane's centre, moving at its current speed).
MOBIL changes lane when the target lane's IDM speed after the horizon beats the current
lane's by ``threshold`` and the agent behind in that lane would not have to brake harder
than ``safe_decel``. Proposals are ranked by lane choice first, then by how close their
target speed is to IDM's speed after the horizon.
"""

from __future__ import annotations

import numpy as np
import torch

from cpbp.planning.pipeline import LANE_OFFSET_M as LANE_OFFSET
from cpbp.planning.scored import ScoredWindows
from womd_tools.behaviour.frenet import Lateral
from womd_tools.timing import STEP_S


def _idm_rollout(
    v: np.ndarray,
    gap: np.ndarray,
    v_lead: np.ndarray,
    limit: np.ndarray,
    steps: int = 50,
    dt: float = STEP_S,
) -> np.ndarray:
    """Speed after ``steps`` of IDM behind a leader at constant speed; ``(B,)`` arrays."""
    a_max, b_comf, headway, s0 = 1.5, 2.0, 1.5, 2.0
    v, gap = v.copy(), gap.copy()
    for _ in range(steps):
        star = s0 + np.maximum(v * headway + v * (v - v_lead) / (2 * np.sqrt(a_max * b_comf)), 0)
        accel = a_max * (1 - (v / np.maximum(limit, 0.5)) ** 4 - (star / np.maximum(gap, 0.5)) ** 2)
        accel = np.clip(accel, -8.0, a_max)
        v = np.maximum(v + accel * dt, 0.0)
        gap = gap + (v_lead - v) * dt
    return v


def idm_mobil_scores(
    data: ScoredWindows, threshold: float = 1.0, safe_decel: float = 3.0
) -> np.ndarray:
    """``(W, M)`` scores (higher = preferred) that rank proposals as IDM + MOBIL would."""
    x, y, speed, length = (data.others[..., i] for i in range(4))
    alive = data.others_alive
    v, av_length = data.av_speed, data.av_length
    rows = np.arange(len(v))
    limit = data.target_speed.max(axis=1)
    final = {}
    allowed = {
        Lateral.KEEP: np.ones(len(v), bool),
        Lateral.LEFT: data.lane_valid(Lateral.LEFT),
        Lateral.RIGHT: data.lane_valid(Lateral.RIGHT),
    }
    for lane, offset in (
        (Lateral.KEEP, 0.0),
        (Lateral.LEFT, LANE_OFFSET),
        (Lateral.RIGHT, -LANE_OFFSET),
    ):
        in_lane = alive & (np.abs(y - offset) < 1.8)
        half = (length + av_length[:, None]) / 2
        ahead = np.where(in_lane & (x > 0), x - half, np.inf)
        lead = np.argmin(ahead, axis=1)
        gap = ahead[rows, lead]
        v_lead = np.where(np.isfinite(gap), speed[rows, lead], limit)
        gap = np.where(np.isfinite(gap), gap, 1e3)
        final[lane] = _idm_rollout(v, gap, v_lead, limit)
        if lane != Lateral.KEEP:
            behind = np.where(in_lane & (x <= 0), -x - half, np.inf)
            follower = np.argmin(behind, axis=1)
            back_gap = behind[rows, follower]
            v_f = speed[rows, follower]
            star = 2.0 + np.maximum(v_f * 1.5 + v_f * (v_f - v) / (2 * np.sqrt(3.0)), 0)
            brake = 1.5 * (1 - (star / np.maximum(back_gap, 0.5)) ** 2)
            allowed[lane] = allowed[lane] & ((brake > -safe_decel) | ~np.isfinite(back_gap))
    gain_left = np.where(allowed[Lateral.LEFT], final[Lateral.LEFT] - final[Lateral.KEEP], -np.inf)
    gain_right = np.where(
        allowed[Lateral.RIGHT], final[Lateral.RIGHT] - final[Lateral.KEEP], -np.inf
    )
    chosen = np.where(
        np.maximum(gain_left, gain_right) > threshold,
        np.where(gain_left >= gain_right, Lateral.LEFT, Lateral.RIGHT),
        Lateral.KEEP,
    )
    target = np.choose(chosen, [final[Lateral.KEEP], final[Lateral.LEFT], final[Lateral.RIGHT]])
    scores = -np.abs(data.target_speed - target[:, None]) - 100.0 * (
        data.lateral != chosen[:, None]
    )
    ranked: np.ndarray = np.where(data.valid, scores, -np.inf)
    return ranked


def _proposal_inputs(data: ScoredWindows) -> np.ndarray:
    """Per proposal: its seven features, target speed, lateral one-hot, end point."""
    lateral = np.eye(len(Lateral))[data.lateral]
    return np.concatenate(
        [data.features, data.target_speed[..., None] / 10.0, lateral, data.ends / 50.0], axis=-1
    )


def _window_inputs(data: ScoredWindows) -> np.ndarray:
    """Per window: what the regressor sees (the keep-lane proposals' features and the
    speed grid, and which lanes exist), flattened."""
    keep = data.lateral[0] == Lateral.KEEP
    count = len(data)
    return np.concatenate(
        [
            data.features[:, keep].reshape(count, -1),
            data.target_speed[:, keep] / 10.0,
            data.lane_valid(Lateral.LEFT)[:, None],
            data.lane_valid(Lateral.RIGHT)[:, None],
        ],
        axis=1,
    )


def train_classifier(data: ScoredWindows, steps: int = 500, seed: int = 0) -> torch.nn.Module:
    """NN classifier: an MLP scores every proposal; cross-entropy against the label."""
    torch.manual_seed(seed)
    x = torch.as_tensor(_proposal_inputs(data), dtype=torch.float32)
    valid = torch.as_tensor(data.valid)
    label = torch.as_tensor(data.label, dtype=torch.long)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[-1], 64), torch.nn.ReLU(), torch.nn.Linear(64, 1)
    )
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-2, weight_decay=1e-4)
    for _ in range(steps):
        logits = net(x)[..., 0].masked_fill(~valid, float("-inf"))
        loss = torch.nn.functional.cross_entropy(logits, label)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return net.eval()


def classifier_scores(net: torch.nn.Module, data: ScoredWindows) -> np.ndarray:
    with torch.no_grad():
        x = torch.as_tensor(_proposal_inputs(data), dtype=torch.float32)
        scores: np.ndarray = net(x)[..., 0].numpy()
    ranked: np.ndarray = np.where(data.valid, scores, -np.inf)
    return ranked


def train_regressor(data: ScoredWindows, steps: int = 500, seed: int = 0) -> torch.nn.Module:
    """NN regressor: an MLP predicts the label's target speed (regression) and lateral
    choice (classification) from the window; proposals are ranked by lateral, then speed."""
    torch.manual_seed(seed)
    x = torch.as_tensor(_window_inputs(data), dtype=torch.float32)
    rows = np.arange(len(data))
    speed = torch.as_tensor(data.target_speed[rows, data.label] / 10.0, dtype=torch.float32)
    lateral = torch.as_tensor(data.lateral[rows, data.label], dtype=torch.long)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[-1], 64), torch.nn.ReLU(), torch.nn.Linear(64, 4)
    )
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-2, weight_decay=1e-4)
    for _ in range(steps):
        out = net(x)
        loss = torch.nn.functional.mse_loss(out[:, 0], speed) + torch.nn.functional.cross_entropy(
            out[:, 1:], lateral
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return net.eval()


def regressor_scores(net: torch.nn.Module, data: ScoredWindows) -> np.ndarray:
    with torch.no_grad():
        out = net(torch.as_tensor(_window_inputs(data), dtype=torch.float32)).numpy()
    speed = out[:, 0] * 10.0
    lateral = out[:, 1:].argmax(axis=1)
    scores = -np.abs(data.target_speed - speed[:, None]) - 100.0 * (
        data.lateral != lateral[:, None]
    )
    ranked: np.ndarray = np.where(data.valid, scores, -np.inf)
    return ranked
