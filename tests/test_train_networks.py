"""MinkowskiEngine's initialisation, and the paper's variants as method configs and networks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from vinebench.errors import VinebenchError
from vinebench.methods.minkowski_nets import MinkUNeXt, MinkUNeXtVINE, build_network, count_parameters
from vinebench.nn import Convolution, kaiming_normal_
from vinebench.protocols.suites import SUITES
from vinebench.registry import build_method, parse_method_spec, resolve_method

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def test_kaiming_normal_uses_minkowski_engines_fans():
    # 1x1x1 kernel (C_in, C_out): MinkowskiEngine treats it as a Linear weight, fan_out = size(0)
    # = C_in; torch's own kaiming_normal_ on a 2-D tensor does the same, draw for draw.
    a, b = torch.empty(32, 128), torch.empty(32, 128)
    torch.manual_seed(3)
    kaiming_normal_(a, mode="fan_out")
    torch.manual_seed(3)
    torch.nn.init.kaiming_normal_(b, mode="fan_out", nonlinearity="relu")
    assert torch.equal(a, b)
    # (K, C_in, C_out): fan_out = C_out * K (torch's own 3-D rule would use C_in * C_out)
    k, want = torch.empty(27, 32, 128), torch.empty(27, 32, 128)
    torch.manual_seed(4)
    kaiming_normal_(k, mode="fan_out")
    torch.manual_seed(4)
    want.normal_(0.0, math.sqrt(2.0 / (128 * 27)))
    assert torch.equal(k, want)
    torch.manual_seed(5)
    kaiming_normal_(k, mode="fan_in")
    assert k.std().item() == pytest.approx(math.sqrt(2.0 / (32 * 27)), rel=0.02)


def test_network_init_gives_1x1_convolutions_and_shortcuts_the_input_fan():
    torch.manual_seed(0)
    net = MinkUNeXtVINE()
    conv = net.block5[0].conv  # 1x1x1, 320 -> 192
    shortcut = net.block2[0].downsample[0]  # 1x1x1, 32 -> 64
    assert isinstance(conv, Convolution) and conv.kernel.shape == (320, 192)
    assert conv.kernel.std().item() == pytest.approx(math.sqrt(2.0 / 320), rel=0.02)
    assert shortcut.kernel.std().item() == pytest.approx(math.sqrt(2.0 / 32), rel=0.05)
    k3 = net.block4[0].pwconv1.kernel  # (27, 256, 1024)
    assert k3.std().item() == pytest.approx(math.sqrt(2.0 / (1024 * 27)), rel=0.02)


def test_defaults_keep_todays_networks_and_descriptors():
    for name, params in (("minkunext", 43_477_473), ("minkunext_vine", 27_855_841)):
        m = build_method(name, device="cpu")
        assert m.meta.params == params == resolve_method(name).entry.meta.params
    vine = build_method("minkunext_vine", device="cpu")
    assert (vine.meta.dim, vine.meta.nested_dims) == (192, (64, 128, 192))
    assert isinstance(vine.network, MinkUNeXtVINE)
    assert build_method("minkloc3dv2", device="cpu").meta.dim == 256


def test_every_suite_variant_builds_with_a_json_config():
    specs = {m for s in SUITES.values() for m in s.methods
             if parse_method_spec(m)[0] in ("minkunext", "minkunext_vine")}
    assert {f"minkunext+design{i}" for i in range(1, 5)} <= specs
    assert {f"minkunext_vine+design{i}" for i in range(5, 10)} <= specs
    for spec in sorted(specs):
        name, variant = parse_method_spec(spec)
        config = resolve_method(name).entry.config_for(variant)
        assert json.loads(json.dumps(config)) == config


def test_variant_configs_select_network_descriptor_and_loss():
    def cfg(spec):
        name, variant = parse_method_spec(spec)
        return resolve_method(name).entry.config_for(variant)

    assert cfg("minkunext+design1")["normalise"] is False
    assert cfg("minkunext+design2")["quantization_size"] == 0.1
    assert cfg("minkunext+design4")["loss"] == "contrastive"
    assert cfg("minkunext+dim16")["dim"] == 16
    d6 = cfg("minkunext_vine+design6")
    assert (d6["descriptor"], d6["loss"], d6["second_descriptor"]) == ("global", "multi_tsap",
                                                                       "intermediate")
    assert cfg("minkunext_vine+design7")["loss"] == "multi_tsap3"
    assert cfg("minkunext_vine+design9") == cfg("minkunext_vine")


def test_variant_networks_are_built_from_their_config():
    dim64 = build_network("minkunext", cfg := resolve_method("minkunext").entry.config_for("dim64"))
    assert isinstance(dim64, MinkUNeXt) and dim64.final.kernel.shape == (128, 64)
    assert count_parameters(dim64) == 43_477_473 - 128 * (512 - 64) - (512 - 64)  # final conv
    assert cfg["dim"] == 64
    d6 = build_method("minkunext_vine+design6", device="cpu")
    assert isinstance(d6.network, MinkUNeXt) and hasattr(d6.network, "GeM_pool_intermediate")
    assert d6.meta.dim == 192 and d6.meta.nested_dims == ()
    d8 = build_method("minkunext_vine+design8", device="cpu")
    assert not hasattr(d8.network, "GeM_pool_intermediate") and d8.meta.nested_dims == (64, 128, 192)
    clouds = [np.random.default_rng(i).uniform(-30, 30, (400, 3)).astype(np.float32) for i in range(2)]
    batch = d6.training_batch(clouds)
    out = d6.training_module()(batch)
    assert set(out) == {"global", "intermediate"}
    assert out["global"].shape == (2, 192) and out["intermediate"].shape == (2, 192)
    d6.initialise(1)
    d6.allow_untrained = True
    emb = d6.embed(clouds)
    np.testing.assert_allclose(emb, d6.network.eval()(batch).detach().numpy(), rtol=1e-5, atol=1e-6)


def test_bad_network_settings_are_one_line_errors():
    cases = [
        ({"descriptor": "intermediate", "dim": 64}, "minkunext", "intermediate descriptor has 192"),
        ({"loss": "triplet"}, "minkunext", "loss='triplet'"),
        ({"loss": "multi_tsap"}, "minkunext", "needs second_descriptor"),
        ({"second_descriptor": "global"}, "minkunext", "needs loss multi_tsap"),
        ({"loss": "multi_tsap", "second_descriptor": "global"}, "minkunext_vine",
         "has only the intermediate descriptor"),
        ({"nested_dims": [64, 100]}, "minkunext_vine", "nested_dims"),
        ({"descriptor": "intermediate"}, "minkloc3dv2", "use global"),
    ]
    for overrides, name, message in cases:
        with pytest.raises(VinebenchError, match=message) as info:
            build_method(name, device="cpu", **overrides)
        assert "\n" not in str(info.value)
