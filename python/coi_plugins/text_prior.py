"""An example goal-producer plugin: the committed text prior (STEVE-1 text: the CVAE decoder
from the instruction's sentence embedding to a PolicyNet goal map, z = 0) in numpy, the same
network as `models/src/text_prior.rs`.

It reads the instruction's MiniLM embedding from the committed cache
(`instruction_embeddings.safetensors`: the 72 phrasings of `instructions/phrasings.toml`), so it
gives goals for those phrasings only; for any other text it gives none (the Rust producer runs
MiniLM itself). Use it as `producer = "python"`, `plugin = "coi_plugins.text_prior:TextPrior"`.
"""

import json
from pathlib import Path

import numpy as np

from . import safetensors


class TextPrior:
    """`produce(frame, instruction)` → the goal embedding (float32, 972) or None."""

    def __init__(self, config):
        weights = Path(config["weights_dir"])
        self.fc = []
        tensors = safetensors.load(weights / "text_prior.safetensors")
        for i in range(3):
            self.fc.append((tensors[f"decoder.fc.{i}.weight"], tensors[f"decoder.fc.{i}.bias"]))
        card = json.loads((weights / "text_prior.json").read_text())
        self.latent_dim = card["config"]["latent_dim"]
        rows = json.loads((weights / "instruction_embeddings.json").read_text())
        embeddings = safetensors.load(weights / "instruction_embeddings.safetensors")["embeddings"]
        self.texts = {row["text"]: embeddings[i] for i, row in enumerate(rows)}

    def goal(self, instruction):
        """The prior's goal for `instruction`, or None for a phrasing it has no embedding of."""
        text = self.texts.get(instruction.strip().lower())
        if text is None:
            return None
        x = np.concatenate([text, np.zeros(self.latent_dim, np.float32)])
        for i, (weight, bias) in enumerate(self.fc):
            x = weight @ x + bias
            if i + 1 < len(self.fc):
                x = np.maximum(x, 0.0)
        return x.astype(np.float32)

    def produce(self, frame, instruction):
        return self.goal(instruction)
