"""Gradient norms of the A3C loss per episode outcome (success, wrong target, timeout) at init.

    python reference/gradnorms.py [--map studio] [--episodes 40] [--authors-models PATH]

Plays episodes on `lsa_sim` with a freshly initialised network sampling its own actions and, for
each episode, computes the global gradient norm of the per-episode A3C loss of SPEC section 4
(and of its policy and value parts alone), as one optimizer step would see it before any clip.
Prints the median and maximum per outcome. With `--authors-models`, the path of the authors'
GDAN `models.py` (kibeomKim/GACE-GDAN, `GACE_GDAN/models.py`), the same is measured for their
network with their loss (GAE with tau = 1, value 0.5 * sum of squared advantages).

With a clip at 10, an episode whose norm is N contributes 10/N of its gradient: the ratio
between the outcomes is what decides which way the policy moves.
"""

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train  # noqa: E402

OUTCOMES = ("success", "wrong", "timeout")


def global_norm(params) -> float:
    return float(torch.sqrt(sum((p.grad.double() ** 2).sum() for p in params if p.grad is not None)))


def norms_of(losses, net) -> list:
    """The global gradient norm of each loss in `losses` (a graph kept for all of them)."""
    out = []
    params = list(net.parameters())
    for loss in losses:
        net.zero_grad(set_to_none=True)
        loss.backward(retain_graph=True)
        out.append(global_norm(params))
    return out


def play(env, obs, policy_step):
    """One episode from `obs` with the actions `policy_step(obs)` samples:
    (the next episode's first observation, rewards, outcome, per-step records of policy_step)."""
    records, rewards = [], []
    while True:
        action, record = policy_step(obs)
        obs, reward, term, trunc, info = env.step(np.array([action]))
        records.append(record)
        rewards.append(float(reward[0]))
        if term[0] or trunc[0]:
            outcome = "success" if info["success"][0] else ("wrong" if term[0] else "timeout")
            return obs, rewards, outcome, records


def reference_norms(env, obs, n_targets, episodes):
    net = train.Policy(n_targets)
    result = {k: [] for k in OUTCOMES}
    while min(len(v) for v in result.values()) < episodes:
        instruction = int(obs["instruction"][0])
        state = net.zero_state(1)
        stacks, actions = [], []

        def step(obs):
            nonlocal state
            with torch.no_grad():
                logits, _, state = net.step(train.to_input(obs["obs"]), torch.tensor([instruction]), state)
                action = int(torch.multinomial(F.softmax(logits, -1), 1))
            stacks.append(obs["obs"][0])
            actions.append(action)
            return action, None

        obs, rewards, outcome, _ = play(env, obs, step)
        if len(result[outcome]) >= episodes:
            continue
        x = train.to_input(np.stack(stacks))
        logits, values = net.unroll(x, torch.full((len(stacks),), instruction))
        returns = torch.from_numpy(train.discounted_returns(rewards, 0.99)).float()
        total, policy, value, entropy = train.a3c_loss(
            logits, values, torch.tensor(actions), returns, 0.01, 0.5)
        result[outcome].append(norms_of([total, policy - 0.01 * entropy, value], net))
    return result


def authors_norms(env, obs, models_path, episodes):
    spec = importlib.util.spec_from_file_location("gdan_models", models_path)
    models = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(models)
    net = models.GDAN()
    result = {k: [] for k in OUTCOMES}
    while min(len(v) for v in result.values()) < episodes:
        instruction = torch.tensor([[int(obs["instruction"][0])]])
        hx, cx = torch.zeros(1, 256), torch.zeros(1, 256)

        def step(obs):
            nonlocal hx, cx
            x = torch.from_numpy(obs["obs"].astype(np.float32) / 255.0)
            _, value, logit, hx, cx = net(x, instruction, hx, cx)
            prob, log_prob = F.softmax(logit, -1), F.log_softmax(logit, -1)
            action = prob.multinomial(1).detach()
            return int(action), (value, log_prob.gather(1, action), -(log_prob * prob).sum(1))

        obs, rewards, outcome, records = play(env, obs, step)
        if len(result[outcome]) >= episodes or len(rewards) < 2:  # their trainer skips 1-step episodes
            continue
        values = [r[0] for r in records] + [torch.zeros(1, 1)]
        big_r, gae = torch.zeros(1, 1), torch.zeros(1, 1)
        policy_loss, value_loss = 0.0, 0.0
        for i in reversed(range(len(rewards))):
            big_r = 0.99 * big_r + rewards[i]
            advantage = big_r - values[i]
            value_loss = value_loss + advantage.pow(2)
            delta = 0.99 * values[i + 1].data - values[i].data + rewards[i]
            gae = gae * 0.99 + delta
            policy_loss = policy_loss - records[i][1] * gae - 0.01 * records[i][2]
        total = policy_loss + 0.5 * value_loss
        result[outcome].append(norms_of([total.sum(), policy_loss.sum(), (0.5 * value_loss).sum()], net))
    return result


def report(name, result):
    print(f"{name}:")
    print("  outcome   episodes  total (median, max)  policy part  value part")
    for outcome in OUTCOMES:
        a = np.array(result[outcome])
        med = np.median(a, axis=0)
        print(f"  {outcome:<9} {len(a):>8}  {med[0]:7.1f} {a[:, 0].max():7.1f}     {med[1]:7.1f}      {med[2]:7.1f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="studio")
    parser.add_argument("--episodes", type=int, default=40, help="episodes per outcome")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--authors-models", type=Path, help="the authors' GACE_GDAN/models.py")
    args = parser.parse_args()
    import lsa_sim

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    n_targets = len(lsa_sim.map_info(args.map)["targets"])
    env = lsa_sim.make(args.map, num_envs=1, seed=args.seed, copy=True)
    obs, _ = env.reset()
    report("reference network (SPEC section 4)", reference_norms(env, obs, n_targets, args.episodes))
    if args.authors_models:
        if n_targets != 4:
            parser.error("the authors' network has 4 instructions: use a 4-target map")
        report("authors' GDAN network", authors_norms(env, env.reset()[0], args.authors_models, args.episodes))


if __name__ == "__main__":
    main()
