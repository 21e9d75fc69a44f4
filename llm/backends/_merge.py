"""A LoRA adapter (peft safetensors) merged into a GGUF model, written as a new GGUF file.

llama.cpp reads GGUF only, and merged weights decode at the base model's speed
(an unmerged adapter adds seven low-rank products per layer). Each target
tensor is de-quantised, gets ``B @ A * alpha / r`` added and is written again
(F16 by default, or Q8_0 / F32); every other tensor and all metadata (the
tokenizer, the chat template) are copied unchanged, except that F32 also
de-quantises the other tensors (the embeddings, which are the output head).

For the llama architecture (SmolLM2) llama.cpp's converter permutes the rows
of the q and k projections (its RoPE works on interleaved pairs where Hugging
Face rotates halves), so a delta computed in Hugging Face layout is permuted
the same way before it is added. Gemma's converter does not (its RoPE rotates
halves, as Hugging Face does), so a Gemma delta is added as it is.
The merged file is cached under a name keyed by the base file, the adapter's
files and the output type, so it is made once.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

from .local_config import MERGE_TYPES

__all__ = ["MERGE_TYPES", "adapter_digest", "merge_lora", "merged_model"]

#: peft module name -> llama.cpp tensor name (per block).
_TARGETS = {
    "self_attn.q_proj": "attn_q",
    "self_attn.k_proj": "attn_k",
    "self_attn.v_proj": "attn_v",
    "self_attn.o_proj": "attn_output",
    "mlp.gate_proj": "ffn_gate",
    "mlp.up_proj": "ffn_up",
    "mlp.down_proj": "ffn_down",
}
#: Architectures whose GGUF q/k rows convert_hf_to_gguf permuted (llama.cpp's "norm" RoPE).
_PERMUTED_ARCHS = frozenset({"llama"})
_KEY = re.compile(r"(?:base_model\.model\.)?model\.layers\.(\d+)\.(.+)\.lora_([AB])\.weight$")


def adapter_digest(adapter: Path) -> str:
    """SHA-256 over the adapter's config and weights (what decides the merged model)."""
    digest = hashlib.sha256()
    for name in ("adapter_config.json", "adapter_model.safetensors"):
        digest.update(name.encode())
        digest.update((adapter / name).read_bytes())
    return digest.hexdigest()


def file_digest(path: Path) -> str:
    """A cheap identity of a model file: its name, size and modification time."""
    stat = path.stat()
    return hashlib.sha256(f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}".encode()).hexdigest()


def merged_model(base: Path, adapter: Path, cache_dir: Path, out_type: str = "F16") -> Path:
    """The merged GGUF of ``base`` + ``adapter`` in ``cache_dir`` (made on first use)."""
    key = hashlib.sha256(f"{file_digest(base)}|{adapter_digest(adapter)}|{out_type}".encode()).hexdigest()
    target = cache_dir / f"{base.stem}+{adapter.name}-{out_type}-{key[:16]}.gguf"
    if not target.is_file():
        cache_dir.mkdir(parents=True, exist_ok=True)
        merge_lora(base, adapter, target, out_type)
        _prune(cache_dir, keep=KEEP_MERGED)
    else:
        with contextlib.suppress(OSError):  # most recently used first when pruning
            os.utime(target)
    return target


#: How many merged models the cache keeps (the most recently used; ~244 MB each in F16).
KEEP_MERGED = 4


def _prune(cache_dir: Path, keep: int) -> None:
    merged = sorted(cache_dir.glob("*+*-*.gguf"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in merged[keep:]:
        old.unlink(missing_ok=True)


def merge_lora(base: Path, adapter: Path, target: Path, out_type: str = "F16") -> None:
    """Write ``base`` with ``adapter`` merged into ``target`` (atomically)."""
    import gguf
    import numpy as np

    if out_type not in MERGE_TYPES:
        raise ValueError(f"out_type must be one of {', '.join(MERGE_TYPES)}, got {out_type!r}")
    config = json.loads((adapter / "adapter_config.json").read_text())
    if config.get("use_dora") or config.get("use_rslora") or config.get("fan_in_fan_out"):
        raise ValueError("only plain LoRA adapters can be merged (no DoRA, rsLoRA or fan_in_fan_out)")
    scale = float(config["lora_alpha"]) / float(config["r"])
    deltas = _deltas(adapter, scale)
    reader = gguf.GGUFReader(str(base))
    arch = reader.fields["general.architecture"].contents()
    heads = int(reader.fields[f"{arch}.attention.head_count"].contents())
    kv_heads = int(reader.fields[f"{arch}.attention.head_count_kv"].contents())
    permuted = arch in _PERMUTED_ARCHS
    qtype = gguf.GGMLQuantizationType[out_type]
    tensors: list[tuple[str, Any, Any]] = []
    quantized = tensor_types_quantized()
    for tensor in reader.tensors:
        delta = deltas.pop(tensor.name, None)
        if delta is None and out_type == "F32" and tensor.tensor_type in quantized:
            # F32 throughout (the embeddings, which are also the output head, too): as transformers sees them
            weights = gguf.quants.dequantize(tensor.data, tensor.tensor_type).astype(np.float32)
            tensors.append((tensor.name, weights, qtype))
            continue
        if delta is None:
            tensors.append((tensor.name, tensor.data, tensor.tensor_type))
            continue
        weights = gguf.quants.dequantize(tensor.data, tensor.tensor_type).astype(np.float32)
        if permuted and tensor.name.endswith("attn_q.weight"):
            delta = _permute(delta, heads)
        elif permuted and tensor.name.endswith("attn_k.weight"):
            delta = _permute(delta, kv_heads)
        if delta.shape != weights.shape:
            raise ValueError(f"adapter tensor for {tensor.name} has shape {delta.shape}, not {weights.shape}")
        merged = weights + delta
        data = merged.astype(np.float16) if out_type == "F16" else merged
        if out_type == "Q8_0":
            data = gguf.quants.quantize(merged, qtype)
        tensors.append((tensor.name, data, qtype))
    if deltas:
        raise ValueError(f"adapter tensors without a base tensor: {', '.join(sorted(deltas)[:3])}")
    _write(reader, arch, tensors, target)


def tensor_types_quantized() -> set:
    """The GGUF tensor types that are not plain floats."""
    import gguf

    floats = {gguf.GGMLQuantizationType.F32, gguf.GGMLQuantizationType.F16, gguf.GGMLQuantizationType.BF16}
    return set(gguf.GGMLQuantizationType) - floats


def _deltas(adapter: Path, scale: float) -> dict[str, Any]:
    """llama.cpp tensor name -> ``B @ A * scale`` (Hugging Face row layout, float32)."""
    from safetensors.numpy import load_file

    weights = load_file(str(adapter / "adapter_model.safetensors"))
    pairs: dict[tuple[int, str], dict[str, Any]] = {}
    for key, value in weights.items():
        match = _KEY.search(key)
        if match is None or match.group(2) not in _TARGETS:
            raise ValueError(f"cannot merge adapter tensor {key!r}")
        pairs.setdefault((int(match.group(1)), match.group(2)), {})[match.group(3)] = value
    deltas = {}
    for (layer, module), pair in pairs.items():
        a, b = pair["A"].astype("float32"), pair["B"].astype("float32")
        deltas[f"blk.{layer}.{_TARGETS[module]}.weight"] = (b @ a) * scale
    return deltas


def _permute(weights: Any, heads: int) -> Any:
    """Hugging Face q/k rows -> llama.cpp's (convert_hf_to_gguf's ``permute``)."""
    rows = weights.shape[0]
    return (
        weights.reshape(heads, 2, rows // heads // 2, *weights.shape[1:])
        .swapaxes(1, 2)
        .reshape(weights.shape)
    )


def _write(reader: Any, arch: str, tensors: list[tuple[str, Any, Any]], target: Path) -> None:
    import gguf

    handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".part")
    os.close(handle)
    try:
        writer = gguf.GGUFWriter(temporary, arch=arch, endianess=reader.endianess)
        for field in reader.fields.values():
            if field.name == gguf.Keys.General.ARCHITECTURE or field.name.startswith("GGUF."):
                continue
            kind = field.types[0]
            sub = field.types[-1] if kind == gguf.GGUFValueType.ARRAY else None
            writer.add_key_value(field.name, field.contents(), kind, sub_type=sub)
        for name, data, qtype in tensors:
            writer.add_tensor_info(name, data.shape, data.dtype, data.nbytes, qtype)
        writer.write_header_to_file()
        writer.write_kv_data_to_file()
        writer.write_ti_data_to_file()
        for _, data, _ in tensors:
            writer.write_tensor_data(data, tensor_endianess=reader.endianess)
        writer.close()
        os.chmod(temporary, 0o644)
        os.replace(temporary, target)
    finally:
        Path(temporary).unlink(missing_ok=True)
