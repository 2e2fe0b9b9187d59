"""Independent PyTorch reference learner for the L-SA reproduction (GDAN = A3C + SupCon, or A3C).

Written from the project's SPEC (sections 3-5) and the paper ("L-SA: Learning Under-Explored
Targets in Multi-Target Reinforcement Learning", ICML 2023) only, to cross-check how fast the
Rust learner learns per update. One process, CleanRL style: read it top to bottom.

Method (SPEC section 4, paper Table "Hyperparameters"):
  * network: 4 x [conv 3x3 stride 2 pad 1 -> per-sample per-channel norm (learned affine, no
    running statistics) -> ReLU], channels 32,32,64,64 on a 16x42x42 RGB-D stack in [0, 1];
    flatten 576 -> linear 256 -> ReLU (the "feature extractor"); instruction embedding N->25 ->
    linear 256 -> sigmoid gate multiplied with the features; LSTM cell 256; policy head
    256->128->3 and value head 256->128->1 (ReLU between).
  * A3C loss per episode, back-propagated through the whole episode, returns bootstrapped with 0
    at the episode's end; SupCon (Khosla et al. 2020) on 80 goal states from the goal storage;
    total = L_RL + 0.5 L_SupCon; Adam(amsgrad) lr 7e-5; gradient-norm clip 10.
  * one optimizer step per finished episode ("one update = one episode").
  * goal storage: 100,000 FIFO; a goal state is the stack the agent acted on at its successful
    final step, labelled with the instruction; GDAN sampling (uniform over stored entries) and
    uniformly random instructions (GDAN querying); warm-up: random actions until 1,000 goal states.

Acting vs learning (a choice of this reference, documented here): a pool of `num_envs` envs is
stepped as a batch with the current weights (per-env LSTM state, zeroed at episode start, actions
sampled from the softmax). Every env records its episode (stacks, instruction, actions,
rewards). When an env's episode ends, that episode is re-run with the CURRENT weights -- its T
stacks as one batch through the conv stack, then the LSTM unrolled over the T steps from a zero
state -- and one optimizer step is made. Because the normalisation is per sample, the re-run
computes exactly the function the actor used (up to the weight changes since), and the policy
lag is bounded by the number of updates made while the episode was played (about num_envs),
like A3C with num_envs workers.

Usage:  python train.py --map studio --updates 60000 --eval-every 5000 --out runs/studio-s0
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


# ======================================================================================
# Configuration
# ======================================================================================
@dataclass
class Config:
    method: str = "gdan"
    """'gdan' (A3C + SupCon on the goal storage, uniform sampling, uniform querying) or 'a3c'
    (pure A3C: no goal storage, no warm-up, no SupCon)"""
    map: str = "studio"
    """lsa_sim map name (studio, studio-2n2h, maze-2n2h, studio-6n, studio-3n3h, studio-8n, tiny-2n)"""
    seed: int = 0
    """seed of torch, numpy and the training env pool"""
    updates: int = 60_000
    """number of updates (= trained episodes = optimizer steps) after the warm-up"""
    num_envs: int = 8
    """training envs stepped as one batch with the current policy"""
    threads: int = 1
    """torch.set_num_threads"""
    out: str = "runs/reference"
    """run directory (config.json, train.csv, eval.csv, model.pt)"""

    # --- A3C -------------------------------------------------------------------------
    gamma: float = 0.99
    """discount factor"""
    entropy_coef: float = 0.01
    """beta, weight of the entropy bonus (summed over the episode's steps)"""
    value_coef: float = 0.5
    """weight of the squared advantage in L_RL: value_coef * sum_t (R_t - V_t)^2"""
    lr: float = 7e-5
    """Adam learning rate (AMSGrad on)"""
    adam_eps: float = 1e-8
    """Adam's epsilon, added to the square root of the second moment"""
    max_grad_norm: float = float("inf")
    """clip of each update's global gradient norm (torch.nn.utils.clip_grad_norm_); inf: none.
    The paper's 10 makes the agent avoid every target (docs/learning-check/README.md)"""

    # --- SupCon and goal storage ------------------------------------------------------
    supcon_coef: float = 0.5
    """eta: total loss = L_RL + eta * L_SupCon"""
    supcon_batch: int = 80
    """goal states per SupCon batch"""
    supcon_temperature: float = 0.07
    """tau_s"""
    storage_capacity: int = 100_000
    """goal storage capacity (one global FIFO)"""
    warmup: int = 1_000
    """random-action warm-up until the storage holds this many goal states (gdan only)"""

    # --- evaluation and logging -------------------------------------------------------
    eval_every: int = 5_000
    """evaluate every this many updates (also at update 0 and at the end)"""
    eval_episodes: int = 500
    """greedy evaluation episodes with uniformly random instructions"""
    eval_envs: int = 25
    """evaluation env pool size; each env plays eval_episodes / eval_envs episodes"""
    eval_seed: int = 12345
    """seed of the evaluation pool and its instructions: every evaluation plays the same episodes"""
    log_every: int = 100
    """write a train.csv row every this many updates"""
    progress_seconds: float = 30.0
    """print a progress line at most this often"""


def parse_args(argv: Optional[Sequence[str]] = None) -> Config:
    cfg = Config()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Config):
        flag = "--" + f.name.replace("_", "-")
        p.add_argument(flag, type=type(getattr(cfg, f.name)), default=getattr(cfg, f.name))
    args = p.parse_args(argv)
    cfg = Config(**vars(args))
    if cfg.method not in ("gdan", "a3c"):
        p.error(f"--method must be 'gdan' or 'a3c', got {cfg.method!r}")
    if cfg.eval_episodes % cfg.eval_envs != 0:
        p.error(f"--eval-episodes ({cfg.eval_episodes}) must be a multiple of --eval-envs ({cfg.eval_envs})")
    if cfg.warmup < cfg.supcon_batch and cfg.method == "gdan":
        p.error(f"--warmup ({cfg.warmup}) must be at least --supcon-batch ({cfg.supcon_batch})")
    return cfg


# ======================================================================================
# Network
# ======================================================================================
def per_sample_norm(channels: int) -> nn.Module:
    """Per-sample, per-channel normalisation over H x W with a learned scale and shift, no running
    statistics: equal to BatchNorm2d(track_running_stats=False) applied to one sample at a time
    (the authors' GDAN code acts with batch 1), so batching never changes the function."""
    return nn.GroupNorm(channels, channels, eps=1e-5, affine=True)


class Policy(nn.Module):
    """Feature extractor + gated attention + LSTM + policy and value heads (SPEC section 4)."""

    def __init__(self, n_targets: int, n_actions: int = 3, hidden: int = 256):
        super().__init__()
        layers: List[nn.Module] = []
        c_in = 16
        for c_out in (32, 32, 64, 64):  # 42 -> 21 -> 11 -> 6 -> 3
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), per_sample_norm(c_out), nn.ReLU()]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Linear(64 * 3 * 3, hidden)
        self.embedding = nn.Embedding(n_targets, 25)
        self.attention = nn.Linear(25, hidden)
        # nn.LSTM with one layer is the LSTM cell's equations, unrolled by one fused call.
        self.lstm = nn.LSTM(hidden, hidden)
        self.policy = nn.Sequential(nn.Linear(hidden, 128), nn.ReLU(), nn.Linear(128, n_actions))
        self.value = nn.Sequential(nn.Linear(hidden, 128), nn.ReLU(), nn.Linear(128, 1))
        self.hidden = hidden

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 16, 42, 42) float in [0, 1] -> (B, 256) feature-extractor output (after ReLU)."""
        return F.relu(self.fc(self.conv(x).flatten(1)))

    def gated(self, x: torch.Tensor, instruction: torch.Tensor) -> torch.Tensor:
        """(B, 16, 42, 42), (B,) int64 -> (B, 256) features gated by the instruction."""
        gate = torch.sigmoid(self.attention(self.embedding(instruction)))
        return self.features(x) * gate

    def heads(self, h: torch.Tensor):
        """(..., 256) LSTM output -> logits (..., 3), value (...)."""
        return self.policy(h), self.value(h).squeeze(-1)

    def step(self, x, instruction, state):
        """One acting step for a batch of envs: x (B,16,42,42), instruction (B,), state = (h, c)
        each (1, B, 256) -> logits (B, 3), value (B,), new state."""
        g = self.gated(x, instruction)
        out, state = self.lstm(g.unsqueeze(0), state)
        logits, value = self.heads(out[0])
        return logits, value, state

    def unroll(self, x: torch.Tensor, instruction: torch.Tensor):
        """A whole episode from a zero LSTM state: x (T,16,42,42), instruction (T,) ->
        logits (T, 3), values (T,). The conv stack sees the T stacks as one batch."""
        g = self.gated(x, instruction)
        out, _ = self.lstm(g.unsqueeze(1))  # (T, 1, 256), zero initial state
        return self.heads(out[:, 0])

    def zero_state(self, batch: int):
        z = torch.zeros(1, batch, self.hidden)
        return (z, z.clone())


def to_input(stacks: np.ndarray) -> torch.Tensor:
    """uint8 (B, 16, 42, 42) -> float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(stacks)).float().div_(255.0)


# ======================================================================================
# Losses
# ======================================================================================
def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """R_t = r_t + gamma * R_{t+1}, with R_T = 0 (bootstrap 0 at the episode's end)."""
    out = np.zeros(len(rewards), dtype=np.float64)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        running = float(rewards[t]) + gamma * running
        out[t] = running
    return out


def a3c_loss(logits, values, actions, returns, entropy_coef: float, value_coef: float):
    """A3C loss of one episode, summed over its T steps:
        sum_t -log pi(a_t) * (R_t - V_t).detach() - beta * H(pi_t) + value_coef * (R_t - V_t)^2
    logits (T, A), values (T,), actions (T,) int64, returns (T,) float.
    Returns (total, policy_loss, value_loss, entropy_sum); value_loss includes value_coef."""
    assert logits.dim() == 2 and values.shape == (logits.shape[0],), (logits.shape, values.shape)
    assert actions.shape == values.shape == returns.shape, (actions.shape, values.shape, returns.shape)
    log_probs = F.log_softmax(logits, dim=-1)
    entropy = -(log_probs.exp() * log_probs).sum(-1)
    log_pi_a = log_probs.gather(1, actions.view(-1, 1)).squeeze(1)
    advantage = returns - values
    policy_loss = -(log_pi_a * advantage.detach()).sum()
    value_loss = value_coef * advantage.pow(2).sum()
    entropy_sum = entropy.sum()
    total = policy_loss + value_loss - entropy_coef * entropy_sum
    return total, policy_loss, value_loss, entropy_sum


def supcon_loss(features: torch.Tensor, labels: torch.Tensor, temperature: float) -> torch.Tensor:
    """Supervised contrastive loss (Khosla et al. 2020, L_out), one view per sample.

    features (B, D) (L2-normalised here), labels (B,). For anchor i with positives P(i) (same
    label, not i): l_i = -1/|P(i)| sum_{p in P(i)} log( exp(z_i.z_p/tau) / sum_{k != i} exp(z_i.z_k/tau) ).
    The loss is the mean of l_i over anchors with at least one positive (0 if there is none)."""
    assert features.dim() == 2 and labels.shape == (features.shape[0],), (features.shape, labels.shape)
    z = F.normalize(features, dim=1)
    b = z.shape[0]
    logits = z @ z.t() / temperature
    self_mask = torch.eye(b, dtype=torch.bool, device=z.device)
    logits = logits.masked_fill(self_mask, float("-inf"))
    log_prob = logits - torch.logsumexp(logits, dim=1, keepdim=True)
    positives = (labels.view(-1, 1) == labels.view(1, -1)) & ~self_mask
    n_pos = positives.sum(1)
    has_pos = n_pos > 0
    if not bool(has_pos.any()):
        return features.sum() * 0.0
    # masked_fill, not multiplication: the diagonal holds -inf.
    pos_log_prob = log_prob.masked_fill(~positives, 0.0).sum(1)
    per_anchor = -pos_log_prob[has_pos] / n_pos[has_pos]
    return per_anchor.mean()


# ======================================================================================
# Goal storage
# ======================================================================================
class GoalStorage:
    """Fixed-capacity FIFO of (goal state uint8 (16,42,42), instruction). Sampling is uniform over
    the stored entries (GDAN: each target in proportion to its storage share)."""

    def __init__(self, capacity: int, n_targets: int, rng: np.random.Generator):
        # np.empty: pages are only touched (and committed) as the storage fills.
        self.states = np.empty((capacity, 16, 42, 42), dtype=np.uint8)
        self.labels = np.empty(capacity, dtype=np.int64)
        self.capacity = capacity
        self.size = 0
        self.next = 0
        self.added = np.zeros(n_targets, dtype=np.int64)
        self.rng = rng

    def add(self, state: np.ndarray, label: int) -> None:
        self.states[self.next] = state
        self.labels[self.next] = label
        self.next = (self.next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.added[label] += 1

    def sample(self, batch: int):
        idx = self.rng.choice(self.size, size=batch, replace=False)
        idx.sort()
        return self.states[idx], self.labels[idx]

    def shares(self, n_targets: int) -> np.ndarray:
        counts = np.bincount(self.labels[: self.size], minlength=n_targets)
        return counts / max(self.size, 1)


# ======================================================================================
# Evaluation
# ======================================================================================
class Evaluator:
    """Greedy (arg-max) play of a fixed set of episodes: a separate pool replayed from eval_seed,
    each env playing its first eval_episodes / eval_envs episodes, with instructions drawn
    uniformly at random once from eval_seed and set with set_instructions."""

    def __init__(self, lsa_sim, cfg: Config, n_targets: int):
        self.env = lsa_sim.make(cfg.map, cfg.eval_envs, seed=cfg.eval_seed, num_threads=1, copy=True)
        self.cfg = cfg
        self.n_targets = n_targets
        self.quota = cfg.eval_episodes // cfg.eval_envs
        # table[i, k]: instruction of env i's k-th episode (one spare column).
        rng = np.random.default_rng(cfg.eval_seed)
        self.table = rng.integers(0, n_targets, size=(cfg.eval_envs, self.quota + 1), dtype=np.int64)

    @torch.no_grad()
    def run(self, net: Policy):
        env, n, quota = self.env, self.cfg.eval_envs, self.quota
        rows = np.arange(n)
        started = np.zeros(n, dtype=np.int64)  # index of the episode each env is playing
        env.set_instructions(self.table[:, 0])
        obs, _ = env.reset(seed=self.cfg.eval_seed)
        assert np.array_equal(obs["instruction"], self.table[:, 0]), "set_instructions not applied at reset"
        env.set_instructions(self.table[rows, np.minimum(started + 1, quota)])
        state = net.zero_state(n)
        success = np.zeros(self.n_targets, dtype=np.int64)
        count = np.zeros(self.n_targets, dtype=np.int64)
        while started.min() < quota:
            instr = np.array(obs["instruction"])
            logits, _, state = net.step(to_input(obs["obs"]), torch.from_numpy(instr), state)
            actions = logits.argmax(-1).numpy()
            obs, _, term, trunc, info = env.step(actions)
            done = np.flatnonzero(term | trunc)
            if done.size == 0:
                continue
            for i in done:
                if started[i] < quota:
                    t = int(info["target"][i])
                    assert t == self.table[i, started[i]], "evaluation instruction mismatch"
                    count[t] += 1
                    success[t] += int(bool(info["success"][i]))
                started[i] += 1
            state[0][:, done] = 0.0
            state[1][:, done] = 0.0
            env.set_instructions(self.table[rows, np.minimum(started + 1, quota)])
        assert count.sum() == self.cfg.eval_episodes
        per_target = success / np.maximum(count, 1)
        return success.sum() / count.sum(), per_target, count


# ======================================================================================
# Training
# ======================================================================================
class Episode:
    __slots__ = ("stacks", "actions", "rewards", "instruction")

    def __init__(self):
        self.stacks: List[np.ndarray] = []
        self.actions: List[int] = []
        self.rewards: List[float] = []
        self.instruction = -1


TRAIN_COLUMNS = [
    "updates", "episodes", "warmup_episodes", "steps", "wall_s", "entropy", "train_success",
    "episode_return", "episode_length", "policy_loss", "value_loss", "supcon_loss", "grad_norm",
    "updates_per_s", "update_ms", "storage_size",
]


def main(argv: Optional[Sequence[str]] = None) -> int:
    cfg = parse_args(argv)
    import lsa_sim  # imported here so the unit tests need no simulator

    # --- setup ---------------------------------------------------------------------------
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    os.makedirs(cfg.out, exist_ok=True)
    with open(os.path.join(cfg.out, "config.json"), "w") as f:
        # Strict JSON has no infinity: "no clip" is written as null.
        settings = {k: (None if v == float("inf") else v) for k, v in dataclasses.asdict(cfg).items()}
        json.dump(settings, f, indent=2, allow_nan=False)

    info = lsa_sim.map_info(cfg.map)
    target_names = [name for name, _ in info["targets"]]
    n_targets = len(target_names)
    envs = lsa_sim.make(cfg.map, cfg.num_envs, seed=cfg.seed, num_threads=1, copy=True)
    evaluator = Evaluator(lsa_sim, cfg, n_targets)
    net = Policy(n_targets)
    params = [p for p in net.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=cfg.lr, eps=cfg.adam_eps, amsgrad=True)
    use_supcon = cfg.method == "gdan"
    storage = GoalStorage(cfg.storage_capacity, n_targets, rng) if use_supcon else None
    print(f"reference: method={cfg.method} map={cfg.map} targets={info['targets']} T={info['max_steps']} "
          f"params={sum(p.numel() for p in params):,} num_envs={cfg.num_envs} threads={cfg.threads}", flush=True)

    eval_file = open(os.path.join(cfg.out, "eval.csv"), "w", newline="")
    eval_csv = csv.writer(eval_file)
    eval_csv.writerow(["updates", "overall_success"] + target_names)
    train_file = open(os.path.join(cfg.out, "train.csv"), "w", newline="")
    train_csv = csv.writer(train_file)
    train_csv.writerow(TRAIN_COLUMNS)

    start = time.time()
    obs, _ = envs.reset(seed=cfg.seed)
    warmup_episodes = 0
    total_steps = 0

    # --- warm-up: uniformly random actions until the goal storage holds `warmup` states -----
    if use_supcon:
        while storage.size < cfg.warmup:
            actions = rng.integers(0, 3, size=cfg.num_envs)
            next_obs, _, term, trunc, step_info = envs.step(actions)
            total_steps += cfg.num_envs
            for i in np.flatnonzero(term | trunc):
                warmup_episodes += 1
                if step_info["success"][i]:
                    storage.add(obs["obs"][i], int(obs["instruction"][i]))
            obs = next_obs
        print(f"warm-up: {storage.size} goal states from {warmup_episodes} random episodes "
              f"({warmup_episodes and storage.size / warmup_episodes:.3f} per episode) in {time.time() - start:.1f} s; "
              f"shares {np.round(storage.shares(n_targets), 3).tolist()}", flush=True)
        obs, _ = envs.reset()  # the learner's episodes start fresh, with the policy acting

    # --- evaluation helper ---------------------------------------------------------------
    eval_seconds = [0.0]  # time spent evaluating, left out of the updates/s figures

    def evaluate(updates: int):
        t0 = time.time()
        overall, per_target, _ = evaluator.run(net)
        eval_seconds[0] += time.time() - t0
        eval_csv.writerow([updates, f"{overall:.4f}"] + [f"{x:.4f}" for x in per_target])
        eval_file.flush()
        print(f"eval @ {updates}: overall {overall:.3f}  " +
              "  ".join(f"{n} {x:.3f}" for n, x in zip(target_names, per_target)) +
              f"  ({time.time() - t0:.1f} s)", flush=True)
        return overall

    evaluate(0)

    # --- one update from one finished episode --------------------------------------------
    def update(ep: Episode):
        x = to_input(np.stack(ep.stacks))
        T = x.shape[0]
        instr = torch.full((T,), ep.instruction, dtype=torch.int64)
        logits, values = net.unroll(x, instr)
        returns = torch.from_numpy(discounted_returns(ep.rewards, cfg.gamma)).float()
        actions = torch.tensor(ep.actions, dtype=torch.int64)
        loss, pl, vl, ent = a3c_loss(logits, values, actions, returns, cfg.entropy_coef, cfg.value_coef)
        sl = torch.zeros(())
        if use_supcon and storage.size >= cfg.warmup:
            g_states, g_labels = storage.sample(cfg.supcon_batch)
            feats = net.features(to_input(g_states))
            sl = supcon_loss(feats, torch.from_numpy(g_labels), cfg.supcon_temperature)
            loss = loss + cfg.supcon_coef * sl
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
        optimizer.step()
        return pl.item(), vl.item(), sl.item(), grad_norm.item(), ent.item() / T

    # --- main loop: act with the batch, update once per finished episode --------------------
    episodes = [Episode() for _ in range(cfg.num_envs)]
    state = net.zero_state(cfg.num_envs)
    updates = 0
    n_episodes = 0
    acc = {k: 0.0 for k in ("pl", "vl", "sl", "gn", "ent", "succ", "ret", "len", "n", "upd_s")}
    learn_start = time.time()
    learn_eval_start = eval_seconds[0]
    last_log_t, last_log_u, last_log_eval = time.time(), 0, eval_seconds[0]
    last_progress = time.time()
    last_row: dict = {}
    while updates < cfg.updates:
        stacks = obs["obs"]
        instr = np.array(obs["instruction"])
        with torch.no_grad():
            logits, _, state = net.step(to_input(stacks), torch.from_numpy(instr), state)
            actions = torch.multinomial(F.softmax(logits, -1), 1).squeeze(1).numpy()
        obs, reward, term, trunc, step_info = envs.step(actions)
        total_steps += cfg.num_envs
        for i in range(cfg.num_envs):
            ep = episodes[i]
            if not ep.actions:
                ep.instruction = int(instr[i])
            ep.stacks.append(stacks[i])
            ep.actions.append(int(actions[i]))
            ep.rewards.append(float(reward[i]))
        done = np.flatnonzero(term | trunc)
        if done.size == 0:
            continue
        state[0][:, done] = 0.0
        state[1][:, done] = 0.0
        finished = []
        for i in done:
            ep = episodes[i]
            assert int(step_info["target"][i]) == ep.instruction, "instruction changed within an episode"
            succ = bool(step_info["success"][i])
            if succ and use_supcon:
                storage.add(stacks[i], ep.instruction)
            finished.append((ep, succ))
            episodes[i] = Episode()
        for ep, succ in finished:
            if updates >= cfg.updates:
                break
            t_update = time.perf_counter()
            pl, vl, sl, gn, ent = update(ep)
            acc["upd_s"] += time.perf_counter() - t_update
            updates += 1
            n_episodes += 1
            for k, v in (("pl", pl), ("vl", vl), ("sl", sl), ("gn", gn), ("ent", ent), ("succ", float(succ)),
                         ("ret", float(sum(ep.rewards))), ("len", float(len(ep.rewards))), ("n", 1.0)):
                acc[k] += v

            # --- logging ---------------------------------------------------------------------
            if updates % cfg.log_every == 0:
                now = time.time()
                n = acc["n"]
                last_row = {
                    "updates": updates, "episodes": n_episodes + warmup_episodes, "warmup_episodes": warmup_episodes,
                    "steps": total_steps, "wall_s": round(now - start, 2), "entropy": acc["ent"] / n,
                    "train_success": acc["succ"] / n, "episode_return": acc["ret"] / n,
                    "episode_length": acc["len"] / n, "policy_loss": acc["pl"] / n, "value_loss": acc["vl"] / n,
                    "supcon_loss": acc["sl"] / n, "grad_norm": acc["gn"] / n,
                    "updates_per_s": (updates - last_log_u)
                    / max(now - last_log_t - (eval_seconds[0] - last_log_eval), 1e-9),
                    "update_ms": 1000.0 * acc["upd_s"] / n,
                    "storage_size": storage.size if storage else 0,
                }
                train_csv.writerow([f"{last_row[c]:.5g}" if isinstance(last_row[c], float) else last_row[c]
                                    for c in TRAIN_COLUMNS])
                train_file.flush()
                acc = {k: 0.0 for k in acc}
                last_log_t, last_log_u, last_log_eval = now, updates, eval_seconds[0]
                if now - last_progress >= cfg.progress_seconds:
                    last_progress = now
                    r = last_row
                    print(f"[{r['wall_s']:7.0f} s] updates {updates} ({r['updates_per_s']:.2f}/s)  "
                          f"success {r['train_success']:.3f}  return {r['episode_return']:.2f}  "
                          f"entropy {r['entropy']:.3f}  pl {r['policy_loss']:.3f}  vl {r['value_loss']:.3f}  "
                          f"supcon {r['supcon_loss']:.3f}  |g| {r['grad_norm']:.1f}  "
                          f"update {r['update_ms']:.0f} ms  storage {r['storage_size']}",
                          flush=True)
            if updates % cfg.eval_every == 0 and updates < cfg.updates:
                evaluate(updates)

    # --- the end -------------------------------------------------------------------------
    final = evaluate(updates)
    torch.save(net.state_dict(), os.path.join(cfg.out, "model.pt"))
    now = time.time()
    wall = now - start
    learn_s = (now - learn_start) - (eval_seconds[0] - learn_eval_start)
    print(f"done: method={cfg.method} map={cfg.map} seed={cfg.seed} updates={updates} "
          f"final_success={final:.3f} wall={wall:.0f}s training={learn_s:.0f}s "
          f"updates/s={updates / max(learn_s, 1e-9):.2f} (acting + learning, without warm-up and evaluations) "
          f"out={cfg.out}", flush=True)
    eval_file.close()
    train_file.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
