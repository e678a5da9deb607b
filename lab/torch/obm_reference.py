"""OBM-Net's inference in PyTorch (eager, CPU, float32): an implementation of the shipped model that
shares no code with the project's candle one, for the fixture `models/tests/torch_reference.rs`
checks the Rust step against.

It reads the architecture from the checkpoint's JSON and the weights from its safetensors by name,
turns each observation of an episode (a line of `obm simulate`) into the model's inputs (the
table one-hot, the offset, 64 of the cloud's points relative to the offset), steps the memory and writes, per step, what the estimator reports:
the attention before and after the top-M suppression, the relevance, and each slot's confidence,
table and class probabilities and offset.

    obm simulate --split test --seed 5 --episodes 1 --out /tmp/episode.jsonl
    python lab/torch/obm_reference.py models/weights/household-a.safetensors /tmp/episode.jsonl \
        models/tests/fixtures/obm-household-a-torch.json

Needs `torch`, `safetensors` and `numpy` from PyPI (lab/torch/requirements.txt); CI does not: the
fixture is committed.
"""

import argparse
import json
import pathlib

import numpy as np
import torch
from safetensors.torch import load_file

# Offsets and point coordinates are a few centimetres; the networks see them scaled by this.
INPUT_SCALE = 10.0


class ObmNet:
    def __init__(self, weights: pathlib.Path):
        meta = json.loads(weights.with_suffix(".json").read_text())
        assert meta["model"] == "obm", f"{weights} holds a {meta['model']} model"
        self.config = meta["config"]
        assert not self.config.get("attend_geometry"), "the geometric attention term is not implemented here"
        self.w = load_file(str(weights))
        dims = self.config["dims"]
        self.tables, self.points, self.classes = dims["tables"], dims["points"], dims["classes"]

    def dense(self, name, x):
        return x @ self.w[f"{name}.weight"].T + self.w[f"{name}.bias"]

    def mlp2(self, name, x, relu_out):
        y = self.dense(f"{name}.l2", torch.relu(self.dense(f"{name}.l1", x)))
        return torch.relu(y) if relu_out else y

    def gru(self, name, x, h):
        """PyTorch's GRU cell arithmetic (gates: reset, update, candidate), written out."""
        d = h.shape[-1]
        gi = x @ self.w[f"{name}.weight_ih_l0"].T + self.w[f"{name}.bias_ih_l0"]
        gh = h @ self.w[f"{name}.weight_hh_l0"].T + self.w[f"{name}.bias_hh_l0"]
        reset = torch.sigmoid(gi[:, :d] + gh[:, :d])
        update = torch.sigmoid(gi[:, d : 2 * d] + gh[:, d : 2 * d])
        candidate = torch.tanh(gi[:, 2 * d :] + reset * gh[:, 2 * d :])
        return update * h + (1 - update) * candidate

    def initial_state(self):
        s = self.w["slots.init"].clone()
        n = torch.full((self.config["slots"],), float(self.config["initial_count"]))
        return s, n

    def encode(self, obs):
        """An observation as the model's encoding e [H] and validity (0 for an empty look)."""
        table = torch.zeros(self.tables)
        offset = torch.zeros(2)
        width = self.config["point_hidden"][1]
        if obs.get("empty"):
            pooled, valid = torch.zeros(width), 0.0
        else:
            table[obs["table"]] = 1.0
            offset = torch.tensor(obs["offset"], dtype=torch.float64).to(torch.float32)
            cloud = torch.tensor(obs["points"], dtype=torch.float64).to(torch.float32)
            # Exactly `points` points: evenly spaced picks, every one once when there are as many.
            if len(cloud) != self.points:
                cloud = cloud[[i * len(cloud) // self.points for i in range(self.points)]]
            # Relative to the detection's offset on the table (x, y), height as it is.
            cloud = torch.cat([cloud[:, :2] - offset, cloud[:, 2:]], dim=1)
            pooled = self.mlp2("point_mlp", cloud * INPUT_SCALE, True).max(dim=0).values
            valid = 1.0
        x = torch.cat([pooled, table, offset * INPUT_SCALE])
        return self.mlp2("encoder", x[None, :], True)[0], valid

    def step(self, state, e, valid):
        c = self.config
        s, n = state
        k = s.shape[0]
        inv_n = 1.0 / (n + 1.0)
        x = torch.cat([s, inv_n[:, None], e[None, :].expand(k, -1)], dim=1)
        attention_raw = torch.softmax(self.mlp2("attend", x, False)[:, 0], dim=0)
        # Top-M: keep the M largest weights, renormalise.
        m = min(c["top_m"], k)
        kept = torch.zeros_like(attention_raw)
        top = torch.topk(attention_raw, m).indices
        kept[top] = attention_raw[top]
        attention = kept / kept.sum()
        u = self.mlp2("update", x, False)
        if c["bounded_update"]:
            u = torch.tanh(u)
        rel_hidden = self.mlp2("relevance_in", x, True).mean(dim=0)
        relevance = torch.sigmoid(self.mlp2("relevance_out", rel_hidden[None, :], False))[0, 0] * valid
        s = s + (attention * relevance)[:, None] * (u - s)
        n = n + attention * valid
        confidence = n / n.sum()
        y = self.mlp2("decoder", s, False)
        t = self.tables
        outputs = {
            "attention_raw": attention_raw,
            "attention": attention,
            "relevance": relevance,
            "confidence": confidence,
            "table_probs": torch.softmax(y[:, :t], dim=1),
            "offset": y[:, t : t + 2] / INPUT_SCALE,
            "class_probs": torch.softmax(y[:, t + 2 : t + 2 + self.classes], dim=1),
        }
        return (self.gru("transition", s, s), n), outputs


def numbers(t):
    return np.asarray(t.detach().numpy(), dtype=np.float64).round(9).tolist()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("weights", type=pathlib.Path)
    parser.add_argument("episode", type=pathlib.Path, help="JSON Lines of `obm simulate`; the first episode is used")
    parser.add_argument("out", type=pathlib.Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    net = ObmNet(args.weights)
    episode = json.loads(args.episode.read_text().splitlines()[0])
    observations = [step["obs"] for step in episode["steps"]]
    state = net.initial_state()
    steps = []
    with torch.no_grad():
        for obs in observations:
            e, valid = net.encode(obs)
            state, out = net.step(state, e, valid)
            steps.append({name: numbers(value) for name, value in out.items()})
    fixture = {
        "what": "OBM-Net's outputs on one episode, computed by lab/torch/obm_reference.py",
        "weights": args.weights.name,
        "torch": torch.__version__,
        "episode": {k: episode[k] for k in ("task", "config", "split", "seed", "episode")},
        "observations": observations,
        "steps": steps,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(fixture, separators=(",", ":")) + "\n")
    print(f"wrote {args.out}: {len(steps)} steps of {args.weights.name}")


if __name__ == "__main__":
    main()
