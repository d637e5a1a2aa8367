"""The torch layers MotionMAE is built from, in numpy, float32, built from weights by parameter name.

Each class takes the weights dict and the torch module's name, so that
``Linear(parameters, "blocks.0.mlp.0")`` is the layer torch calls that.
Weights are laid out once, at load time, the way the matrix products want them,
and what can be folded into a matrix product is: a layer norm's scale and shift
into the linear layer it feeds, the attention's 1 / sqrt(head size) into the
queries. Everything runs on 2-D (tokens, features) arrays or strided views of
them, so that no step copies tokens into another order.
"""

from __future__ import annotations

import math
import threading

import numpy as np

LAYER_NORM_EPS = 1e-5  # torch's default
# An attention's score matrices are made in slices of at most this many values (1 MiB of float32), so that
# the exponentials and the weighted sums of a slice stay in the CPU's cache.
ATTENTION_SCORES_PER_SLICE = 1 << 18
# exp(score) without subtracting each row's largest score first: softmax is the same, and the row's sum of
# exponentials, in these bounds, says no exponential overflowed nor all underflowed (else the slice is redone)
SOFTMAX_SUM_RANGE = (1e-30, 1e30)
GELU_TANH_SCALE = math.sqrt(2.0 / math.pi)


_scratch = threading.local()


def scratch(name: str, shape: tuple[int, ...]) -> np.ndarray:
    """A float32 array of this shape, in memory this thread keeps between calls under ``name`` (as much as
    the largest shape asked for so far), for a temporary that is large and made in every window. Allocated
    and freed per window, such arrays leave the heap's top free, the C library gives it back to the system,
    and the next window pays for it again in page faults (1,900 a window, a tenth of its time)."""
    size = math.prod(shape)
    buffers = _scratch.__dict__.setdefault("buffers", {})
    buffer = buffers.get(name)
    if buffer is None or buffer.size < size:
        buffer = buffers[name] = np.empty(size, dtype=np.float32)
    return buffer[:size].reshape(shape)


def erf(x: np.ndarray) -> np.ndarray:
    """The error function, Abramowitz & Stegun 7.1.26 (absolute error below 1.5e-7: float32's own rounding)."""
    sign = np.sign(x)
    z = np.abs(x)
    t = 1.0 / (1.0 + 0.3275911 * z)
    polynomial = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))))
    return sign * (1.0 - polynomial * np.exp(-z * z))


def gelu_tanh(x: np.ndarray) -> np.ndarray:
    """torch's ``nn.GELU(approximate="tanh")``, 0.5 x (1 + tanh(u)), as the equal x / (1 + exp(-2u)):
    numpy's exp is vectorised where its tanh is not, and the form needs one temporary array."""
    u = x * x
    u *= np.float32(-2.0 * GELU_TANH_SCALE * 0.044715)
    u -= np.float32(2.0 * GELU_TANH_SCALE)
    u *= x  # -2u
    with np.errstate(over="ignore"):
        np.exp(u, out=u)  # inf for very negative x, whose GELU is then x / inf = -0
    u += np.float32(1.0)
    return np.divide(x, u, out=u)


def gelu_erf(x: np.ndarray) -> np.ndarray:
    """torch's ``nn.GELU()``, the exact form."""
    return 0.5 * x * (1.0 + erf(x * (1.0 / math.sqrt(2.0))))


ACTIVATIONS = {"gelu_tanh": gelu_tanh, "gelu_erf": gelu_erf}


class Linear:
    def __init__(self, parameters: dict[str, np.ndarray], name: str, norm: LayerNorm | None = None):
        """``norm``: the layer norm that feeds this layer, whose scale and shift are folded into it
        (call it on :func:`standardise`'s output then)."""
        weight = parameters[f"{name}.weight"].T.astype(np.float64)  # (in, out)
        bias = parameters[f"{name}.bias"].astype(np.float64)
        if norm is not None:  # (z g + b) W + c = z (g W) + (b W + c)
            bias = norm.bias.astype(np.float64) @ weight + bias
            weight = norm.weight.astype(np.float64)[:, None] * weight
        self.weight = np.ascontiguousarray(weight, dtype=np.float32)
        self.bias = bias.astype(np.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        # one matrix product over all leading axes, not one per row of them
        rows = x.reshape(-1, x.shape[-1])
        out = rows @ self.weight
        out += self.bias
        return out.reshape(*x.shape[:-1], self.weight.shape[1])


def standardise(x: np.ndarray) -> np.ndarray:
    """A layer norm without its scale and shift: every row of the last axis to mean 0 and variance 1.
    The means are matrix-vector products: numpy's reductions along a short last axis are slow."""
    rows = x.reshape(-1, x.shape[-1])
    average = np.full(rows.shape[1], 1.0 / rows.shape[1], dtype=np.float32)
    centred = rows - (rows @ average)[:, None]
    variance = np.einsum("ij,ij->i", centred, centred) * np.float32(1.0 / rows.shape[1])
    variance += np.float32(LAYER_NORM_EPS)
    centred *= (1.0 / np.sqrt(variance))[:, None]
    return centred.reshape(x.shape)


class LayerNorm:
    def __init__(self, parameters: dict[str, np.ndarray], name: str):
        self.weight = parameters[f"{name}.weight"]
        self.bias = parameters[f"{name}.bias"]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        normalised = standardise(x)
        normalised *= self.weight
        normalised += self.bias
        return normalised


class MLP:
    """Linear layers (torch Sequential indices ``layer_indices``) with the activation between them;
    ``norm`` is folded into the first."""

    def __init__(self, parameters: dict[str, np.ndarray], name: str, layer_indices, activation, norm=None):
        first, *rest = layer_indices
        self.layers = [Linear(parameters, f"{name}.{first}", norm)]
        self.layers += [Linear(parameters, f"{name}.{index}") for index in rest]
        self.activation = activation

    def __call__(self, x: np.ndarray) -> np.ndarray:
        for layer in self.layers[:-1]:
            x = self.activation(layer(x))
        return self.layers[-1](x)


class Attention:
    """Multi-head self-attention along one axis of tokens (B, X, Y, F): over X (axis 1) for every
    (B, Y), or over Y (axis 2) for every (B, X). softmax(q k^T / sqrt(head size)) v per head, then the
    output projection. ``norm`` (the layer norm before it) is folded into the projection: call it on
    :func:`standardise`'s output."""

    def __init__(self, parameters: dict[str, np.ndarray], name: str, heads: int, norm: LayerNorm | None = None):
        query, key, value = (Linear(parameters, f"{name}.{part}", norm) for part in ("query", "key", "value"))
        width = query.weight.shape[1]
        self.heads, self.head_size = heads, width // heads
        scale = np.float32(1.0 / math.sqrt(self.head_size))
        # one product makes, per token, the queries (already scaled), the keys and per head its values and a
        # column of ones (weight 0, bias 1): the product of the attention weights with it is also their sum
        # (softmax's denominator), with no pass over the weights of its own
        inputs = query.weight.shape[0]
        value_weight = np.concatenate(
            [value.weight.reshape(inputs, heads, self.head_size), np.zeros((inputs, heads, 1), np.float32)], 2
        ).reshape(inputs, -1)
        value_bias = np.concatenate([value.bias.reshape(heads, self.head_size), np.ones((heads, 1), np.float32)], 1)
        weight = np.concatenate([query.weight * scale, key.weight, value_weight], 1)
        bias = np.concatenate([query.bias * scale, key.bias, value_bias.ravel()])
        self.projection = query  # its weights replaced by all three
        self.projection.weight, self.projection.bias = np.ascontiguousarray(weight), bias
        self.output = Linear(parameters, f"{name}.output")

    def __call__(self, tokens: np.ndarray, axis: int) -> np.ndarray:
        b, x, y, width = tokens.shape
        heads, size = self.heads, self.head_size
        projected = self.projection(tokens)  # (B, X, Y, 3 width + heads)
        query = projected[..., :width].reshape(b, x, y, heads, size)
        key = projected[..., width : 2 * width].reshape(b, x, y, heads, size)
        value = projected[..., 2 * width :].reshape(b, x, y, heads, size + 1)
        attended = np.empty((b, x, y, heads, size), dtype=np.float32)
        # views (B, sequences, heads, length, head size): no copies
        order = (0, 2, 3, 1, 4) if axis == 1 else (0, 1, 3, 2, 4)
        query, key, value, out = (array.transpose(order) for array in (query, key, value, attended))
        key = key.swapaxes(-1, -2)
        sequences, length = query.shape[1], query.shape[3]
        scores_per_sequence = b * heads * length * length
        sequence_step = max(1, ATTENTION_SCORES_PER_SLICE // scores_per_sequence)
        row_step = length if sequence_step > 1 else max(1, ATTENTION_SCORES_PER_SLICE // (b * heads * length))
        for first in range(0, sequences, sequence_step):
            part = slice(first, first + sequence_step)
            for row in range(0, length, row_step):
                rows = slice(row, row + row_step)
                _attend(query[:, part, :, rows], key[:, part], value[:, part], out[:, part, :, rows])
        return self.output(attended.reshape(b, x, y, width))


def _attend(query, key_transposed, value_and_ones, out) -> None:
    """softmax(query key^T) value into ``out``; ``value_and_ones`` ends in a column of ones."""
    scores = scratch("scores", (*query.shape[:-1], key_transposed.shape[-1]))
    weighted = scratch("weighted", (*query.shape[:-1], value_and_ones.shape[-1]))
    np.matmul(query, key_transposed, out=scores)
    with np.errstate(over="ignore", invalid="ignore"):  # what overflows is redone below
        np.exp(scores, out=scores)
        np.matmul(scores, value_and_ones, out=weighted)
    sums = weighted[..., -1:]
    low, high = SOFTMAX_SUM_RANGE
    if not (sums.min() > low and sums.max() < high):  # NaN fails too
        scores = query @ key_transposed
        scores -= scores.max(-1, keepdims=True)
        np.exp(scores, out=scores)
        weighted = scores @ value_and_ones
        sums = weighted[..., -1:]
    np.divide(weighted[..., :-1], sums, out=out)
