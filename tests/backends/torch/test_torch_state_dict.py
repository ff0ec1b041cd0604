"""`ir from-torch`: the authors' ANN state dicts into the ANN IR."""

from __future__ import annotations

import numpy as np
import pytest

import snnir

torch = pytest.importorskip("torch")
from torch import nn  # noqa: E402

from backends.torch.state_dict import import_file  # noqa: E402
from nbcore.errors import UserError  # noqa: E402


class MyANN(nn.Module):
    """The authors' layout: a ModuleList of Linear 1-3-2-1, tanh between, linear output."""

    def __init__(self) -> None:
        super().__init__()
        self.layer = nn.ModuleList([nn.Linear(1, 3), nn.Linear(3, 2), nn.Linear(2, 1)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, lin in enumerate(self.layer):
            x = lin(x) if i == len(self.layer) - 1 else torch.tanh(lin(x))
        return x


@pytest.fixture
def model() -> MyANN:
    torch.manual_seed(3)
    m = MyANN().double()
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(0.5)
    return m


def test_round_trip(tmp_path, model: MyANN) -> None:  # noqa: ANN001
    path = tmp_path / "ann.pth"
    torch.save(model.state_dict(), path)
    net = import_file(path)
    assert net.kind == "ann" and net.sizes == {"inputs": 1, "hidden1": 3, "hidden2": 2,
                                               "outputs": 1}
    back = snnir.loads(snnir.dumps(net))
    e = np.linspace(-3, 3, 61)
    with torch.no_grad():
        want = np.clip(model(torch.as_tensor(e)[:, None]).numpy()[:, 0], -3.3, 3.3)
    np.testing.assert_allclose(snnir.reference.compile(back).run(e), want, rtol=0, atol=1e-12)
    assert net.meta["source"] == "ann.pth" and len(net.meta["source_sha256"]) == 64


def test_float32_wrapped_and_scaled(tmp_path, model: MyANN) -> None:  # noqa: ANN001
    path = tmp_path / "ckpt.pth"
    torch.save({"state_dict": model.float().state_dict()}, path)
    net = import_file(path, scale=0.33)
    w = model.layer[2].weight.detach().double().numpy() * 0.33
    np.testing.assert_array_equal(net.nodes[2].weights, w)


def test_pickled_module_is_refused(tmp_path, model: MyANN) -> None:  # noqa: ANN001
    path = tmp_path / "model.pth"
    torch.save(model, path)
    with pytest.raises(UserError) as exc:
        import_file(path)
    msg = str(exc.value)
    assert "\n" not in msg and "torch.save(model.state_dict(), path)" in msg
    assert "MyANN" in msg


@pytest.mark.parametrize("content, match", [
    (b"not a torch file", "torch.load"),
    (b"", "torch.load"),
])
def test_bad_files(tmp_path, content: bytes, match: str) -> None:  # noqa: ANN001
    path = tmp_path / "bad.pth"
    path.write_bytes(content)
    with pytest.raises(UserError, match=match) as exc:
        import_file(path)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("sd, match", [
    ({"layer.0.weight": torch.zeros(3, 1), "layer.0.bias": torch.zeros(3),
      "layer.1.weight": torch.zeros(1, 3)}, "missing layer.1.bias"),
    ({"layer.0.weight": torch.zeros(1, 1), "layer.0.bias": torch.zeros(1)}, "two layers"),
    ({"fc.weight": torch.zeros(1, 1)}, "unexpected key"),
    ({"layer.0.weight": torch.zeros(3, 2), "layer.0.bias": torch.zeros(3),
      "layer.1.weight": torch.zeros(1, 3), "layer.1.bias": torch.zeros(1)}, "shape"),
    ({"layer.0.weight": torch.zeros(3, 1), "layer.0.bias": torch.zeros(3),
      "layer.1.weight": torch.zeros(2, 3), "layer.1.bias": torch.zeros(2)}, "2 outputs"),
    ({"layer.0.weight": torch.full((1, 1), float("nan")), "layer.0.bias": torch.zeros(1),
      "layer.1.weight": torch.zeros(1, 1), "layer.1.bias": torch.zeros(1)}, "non-finite"),
    ([1, 2], "expected a state dict"),
])
def test_bad_state_dicts(tmp_path, sd, match: str) -> None:  # noqa: ANN001
    path = tmp_path / "x.pth"
    torch.save(sd, path)
    with pytest.raises(UserError, match=match):
        import_file(path)
