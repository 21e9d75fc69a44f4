"""Merging a LoRA adapter into a GGUF file: the q/k row order follows the architecture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

gguf = pytest.importorskip("gguf")
safetensors_numpy = pytest.importorskip("safetensors.numpy")

from txrobot.llm.backends._merge import merge_lora  # noqa: E402

HEADS, KV_HEADS, WIDTH, HEAD_DIM = 2, 1, 4, 4


def _base(path: Path, arch: str) -> dict[str, np.ndarray]:
    """A one-layer GGUF of ``arch`` with float32 q, k and v projections."""
    rng = np.random.default_rng(0)
    tensors = {
        "blk.0.attn_q.weight": rng.standard_normal((HEADS * HEAD_DIM, WIDTH)).astype(np.float32),
        "blk.0.attn_k.weight": rng.standard_normal((KV_HEADS * HEAD_DIM, WIDTH)).astype(np.float32),
        "blk.0.attn_v.weight": rng.standard_normal((KV_HEADS * HEAD_DIM, WIDTH)).astype(np.float32),
    }
    writer = gguf.GGUFWriter(str(path), arch=arch)
    writer.add_uint32(f"{arch}.attention.head_count", HEADS)
    writer.add_uint32(f"{arch}.attention.head_count_kv", KV_HEADS)
    for name, data in tensors.items():
        writer.add_tensor(name, data)
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_tensors_to_file()
    writer.close()
    return tensors


def _adapter(folder: Path) -> dict[str, np.ndarray]:
    """A rank-1 adapter on q, k and v whose deltas (alpha / r = 2) are returned in Hugging Face layout."""
    rng = np.random.default_rng(1)
    folder.mkdir()
    (folder / "adapter_config.json").write_text(json.dumps({"r": 1, "lora_alpha": 2}))
    weights, deltas = {}, {}
    for module, rows in (
        ("q_proj", HEADS * HEAD_DIM),
        ("k_proj", KV_HEADS * HEAD_DIM),
        ("v_proj", KV_HEADS * HEAD_DIM),
    ):
        a = rng.standard_normal((1, WIDTH)).astype(np.float32)
        b = rng.standard_normal((rows, 1)).astype(np.float32)
        prefix = f"base_model.model.model.layers.0.self_attn.{module}"
        weights[f"{prefix}.lora_A.weight"], weights[f"{prefix}.lora_B.weight"] = a, b
        deltas[module] = (b @ a) * 2.0
    safetensors_numpy.save_file(weights, str(folder / "adapter_model.safetensors"))
    return deltas


def _permuted(weights: np.ndarray, heads: int) -> np.ndarray:
    rows = weights.shape[0]
    return (
        weights.reshape(heads, 2, rows // heads // 2, *weights.shape[1:])
        .swapaxes(1, 2)
        .reshape(weights.shape)
    )


def _merged(path: Path) -> dict[str, np.ndarray]:
    return {
        t.name: np.array(t.data, dtype=np.float32).reshape(t.data.shape)
        for t in gguf.GGUFReader(str(path)).tensors
    }


@pytest.mark.parametrize(
    "arch, permuted",
    [
        pytest.param("llama", True, id="llama-permutes-q-and-k"),
        pytest.param("gemma3", False, id="gemma3-does-not"),
    ],
)
def test_the_delta_is_added_in_the_row_order_of_the_architecture(tmp_path: Path, arch: str, permuted: bool):
    """Regression: every architecture got llama's q/k permutation, which scrambles a Gemma adapter."""
    base = _base(tmp_path / "base.gguf", arch)
    deltas = _adapter(tmp_path / "adapter")
    merge_lora(tmp_path / "base.gguf", tmp_path / "adapter", tmp_path / "merged.gguf", out_type="F32")
    merged = _merged(tmp_path / "merged.gguf")
    q, k = deltas["q_proj"], deltas["k_proj"]
    if permuted:
        q, k = _permuted(q, HEADS), _permuted(k, KV_HEADS)
    np.testing.assert_allclose(merged["blk.0.attn_q.weight"], base["blk.0.attn_q.weight"] + q, rtol=1e-6)
    np.testing.assert_allclose(merged["blk.0.attn_k.weight"], base["blk.0.attn_k.weight"] + k, rtol=1e-6)
    np.testing.assert_allclose(
        merged["blk.0.attn_v.weight"], base["blk.0.attn_v.weight"] + deltas["v_proj"], rtol=1e-6
    )
