"""What crosses between the grader and the sandbox that runs a student's code: plain data, as JSON.

The grader (the pytest process that decides and records the score) never unpickles anything the
student's process sends, and never imports the student's code: values go over a pipe as one JSON
line per message, with the types the graders pass and get back tagged:

* ``None``, ``bool``, ``int``, ``float`` (NaN and ±inf included), ``str``: as they are;
* a list as a JSON list; a tuple (a namedtuple too, on the way back) ``{"__tuple__": [...]}``; a dict
  ``{"__dict__": [[key, value], ...]}`` (any keys this module can write);
* a NumPy array ``{"__array__": {"dtype": "<f8", "shape": [...], "data": base64 of its bytes}}``
  (numbers and booleans only: an array of objects is not data); a NumPy scalar ``{"__scalar__": ...}``
  the same way; a torch tensor ``{"__tensor__": array, "requires_grad": bool}``;
* the course's own inputs, rebuilt from their data on the other side: a ``physics.Model``
  ``{"__model__": {body_names, dof_names, tree, neutral_q}}``, a ``curriculum.Curriculum``
  ``{"__curriculum__": its table}``, an ``edubiped.envs.rewards.RewardState``
  ``{"__namedtuple__": "RewardState", "fields": {...}}``;
* anything else the student's code returns (an object of its own class, a function): a *handle*
  ``{"__handle__": n, "type": "MilestoneAgent"}``, which the sandbox keeps and the grader reads or
  calls through the sandbox (``remote.RemoteObject``); where no handle can be kept, ``{"__opaque__":
  "a description"}``.

``decode`` rebuilds only these: a tag it does not know, bad base64, a dtype that is not a number or
an array whose bytes do not match its shape raise ``WireError``, and nesting is limited
(``MAX_DEPTH``), so a forged message can make a test fail and nothing else.
"""
import base64
import json
import math

import numpy as np

MAX_DEPTH = 64
_KINDS = "biufc"  # bool, signed and unsigned integers, floats, complex: numbers, never objects


class WireError(ValueError):
    """A message that is not this module's data."""


class Opaque:
    """A value the sandbox could not send as data (described in words) on the grader's side."""

    def __init__(self, description):
        self.description = str(description)[:200]

    def __repr__(self):
        return self.description


def _array(value):
    array = np.asarray(value)  # not ascontiguousarray: it makes a 0-d array 1-d
    if array.dtype.kind not in _KINDS or array.dtype.hasobject:
        raise TypeError(f"an array of dtype {array.dtype} is not numbers")
    return {"dtype": array.dtype.str, "shape": list(array.shape),
            "data": base64.b64encode(array.tobytes()).decode("ascii")}


def _decode_array(data):
    try:
        dtype = np.dtype(str(data["dtype"]))
        shape = tuple(int(n) for n in data["shape"])
        raw = base64.b64decode(data["data"], validate=True)
    except (KeyError, TypeError, ValueError) as error:
        raise WireError(f"an array that is not one: {error}") from None
    if dtype.kind not in _KINDS or dtype.hasobject or any(n < 0 for n in shape):
        raise WireError(f"an array of dtype {dtype} or shape {shape} is not numbers")
    if len(raw) != dtype.itemsize * math.prod(shape):
        raise WireError(f"an array of shape {shape} and dtype {dtype} with {len(raw)} bytes")
    return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()


def _is_tensor(value):
    return type(value).__module__.startswith("torch") and hasattr(value, "detach") and hasattr(value, "requires_grad")


class Encoder:
    """Plain data from a value; ``handle(obj)`` (if given) names an object that is not data
    (the sandbox keeps it and returns its number), else it is described (``Opaque``)."""

    def __init__(self, handle=None):
        self.handle = handle

    def __call__(self, value, depth=0):
        if depth > MAX_DEPTH:
            raise TypeError("nested too deeply")
        kind = type(value)
        if value is None or kind in (bool, int, str):
            return value
        if kind is float:
            return value
        if isinstance(value, np.ndarray):
            try:
                return {"__array__": _array(value)}
            except TypeError:
                return self._other(value, f"an array of shape {value.shape} and dtype {value.dtype}")
        if isinstance(value, np.generic):
            try:
                return {"__scalar__": _array(np.asarray(value))}
            except TypeError:
                return self._other(value, f"a NumPy {type(value).__name__}")
        if _is_tensor(value):
            detached = value.detach().cpu()
            if detached.dtype.is_floating_point and detached.element_size() < 4:
                detached = detached.float()  # float16, bfloat16: NumPy has no bfloat16
            return {"__tensor__": _array(detached.numpy()), "requires_grad": bool(value.requires_grad)}
        if isinstance(value, bool):  # a subclass of bool or int: as the number
            return bool(value)
        if isinstance(value, int):
            return int(value)
        if isinstance(value, float):
            return float(value)
        if type(value).__name__ == "RewardState" and type(value).__module__ == "edubiped.envs.rewards":
            return {"__namedtuple__": "RewardState",
                    "fields": {name: self(getattr(value, name), depth + 1) for name in value._fields}}
        if isinstance(value, tuple):
            return {"__tuple__": [self(v, depth + 1) for v in value]}
        if isinstance(value, list):
            return [self(v, depth + 1) for v in value]
        if isinstance(value, dict):
            return {"__dict__": [[self(k, depth + 1), self(v, depth + 1)] for k, v in value.items()]}
        model = _model_data(value)
        if model is not None:
            return {"__model__": {key: self(v, depth + 1) for key, v in model.items()}}
        if type(value).__name__ == "Curriculum" and type(value).__module__.startswith("curriculum"):
            return {"__curriculum__": self(dict(value.table), depth + 1)}
        return self._other(value, f"{type(value).__name__} object")

    def _other(self, value, description):
        if self.handle is not None:
            number = self.handle(value)
            if number is not None:
                return {"__handle__": number, "type": type(value).__name__}
        return {"__opaque__": description}


def _model_data(value):
    if type(value).__name__ != "Model" or type(value).__module__ != "physics.model":
        return None
    return {"body_names": list(value.body_names), "dof_names": list(value.dof_names),
            "tree": dict(value.tree._asdict()), "neutral_q": value.neutral_configuration()}


class Decoder:
    """A value from plain data; ``handle(number, type name)`` makes the grader's proxy of a handle
    (without one, a handle is described as an Opaque)."""

    def __init__(self, handle=None):
        self.handle = handle

    def __call__(self, data, depth=0):
        if depth > MAX_DEPTH:
            raise WireError("nested too deeply")
        if data is None or type(data) in (bool, int, float, str):
            return data
        if type(data) is list:
            return [self(v, depth + 1) for v in data]
        if type(data) is not dict or len(data) not in (1, 2):
            raise WireError(f"not this module's data: {type(data).__name__}")
        if "__array__" in data:
            return _decode_array(data["__array__"])
        if "__scalar__" in data:
            array = _decode_array(data["__scalar__"])
            if array.shape != ():
                raise WireError("a scalar with a shape")
            return array[()]
        if "__tensor__" in data:
            import torch

            tensor = torch.from_numpy(_decode_array(data["__tensor__"]))
            if data.get("requires_grad") is True and tensor.dtype.is_floating_point:
                tensor.requires_grad_(True)
            return tensor
        if "__tuple__" in data:
            return tuple(self._list(data["__tuple__"], depth))
        if "__dict__" in data:
            pairs = self._list(data["__dict__"], depth)
            try:
                return {key: value for key, value in pairs}
            except (TypeError, ValueError):
                raise WireError("a dict that is not pairs of keys and values") from None
        if "__handle__" in data:
            number, name = data["__handle__"], data.get("type")
            if type(number) is not int or type(name) is not str:
                raise WireError("a handle that is not a number and a type name")
            return self.handle(number, name[:100]) if self.handle else Opaque(f"{name[:100]} object")
        if "__opaque__" in data:
            return Opaque(data["__opaque__"])
        if "__model__" in data:
            from physics.model import Model, Tree

            fields = data["__model__"]
            if type(fields) is not dict:
                raise WireError("a model without its fields")
            fields = {key: self(value, depth + 1) for key, value in fields.items()}
            try:
                return Model(fields["body_names"], fields["dof_names"], Tree(**fields["tree"]), fields["neutral_q"])
            except (KeyError, TypeError, ValueError) as error:
                raise WireError(f"a model that is not one: {error}") from None
        if "__curriculum__" in data:
            from curriculum import Curriculum

            return Curriculum(self(data["__curriculum__"], depth + 1))
        if data.get("__namedtuple__") == "RewardState":
            from edubiped.envs.rewards import RewardState

            fields = data.get("fields")
            if type(fields) is not dict:
                raise WireError("a RewardState without its fields")
            try:
                return RewardState(**{key: self(value, depth + 1) for key, value in fields.items()})
            except TypeError as error:
                raise WireError(f"a RewardState that is not one: {error}") from None
        raise WireError(f"an unknown tag {sorted(data)[0][:40]!r}")

    def _list(self, data, depth):
        if type(data) is not list:
            raise WireError("a container that is not a list")
        return [self(v, depth + 1) for v in data]


def dumps(message):
    """One line of JSON (the message already plain data)."""
    return (json.dumps(message, separators=(",", ":"), allow_nan=True) + "\n").encode("utf-8")


def loads(line):
    """The message of one line; WireError if it is not JSON."""
    try:
        return json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as error:
        raise WireError(f"not a JSON line: {str(error)[:200]}") from None
