"""The network against the official code's reference outputs, and its failure modes."""
import ast
import math
import os
import pathlib
import pickle
import re

import numpy as np
import pytest
import torch

from dptracker_core.model import (
    CheckpointError,
    CheckpointMismatchError,
    ModelInputError,
    UnsafeCheckpointError,
    build_model,
    load_checkpoint,
    parameter_counts,
)
from dptracker_core.model.deform_conv import deform_conv2d
from dptracker_core.model.reference import filled_state_dict, forward_reference, manifest

from reference_data import write_official_checkpoint

TOLERANCES = {"score_map": 5e-6, "size_map": 5e-6, "offset_map": 2e-5, "pred_boxes": 1e-5, "backbone_feat": 5e-5}
PROMPT_KEY_PARTS = ("illumination_prompter", "view_prompter", "viewblock", "illublock")


@pytest.fixture(scope="module", params=["b", "t"])
def variant(request):
    return request.param


@pytest.fixture(scope="module")
def official_checkpoint(tmp_path_factory, variant):
    path = tmp_path_factory.mktemp(f"ckpt_{variant}") / f"DPTrack{variant.upper()}_ep0030.pth.tar"
    return write_official_checkpoint(path, filled_state_dict(variant))


@pytest.fixture(scope="module")
def loaded_model(variant, official_checkpoint):
    model = build_model(variant)
    load_checkpoint(model, official_checkpoint)
    return model


def run_reference_forward(model, reference):
    mask = reference.get("ce_template_mask")
    with torch.no_grad():
        return model(torch.from_numpy(reference["template"]), torch.from_numpy(reference["search"]),
                     ce_template_mask=None if mask is None else torch.from_numpy(mask))


def test_state_dict_matches_manifest(variant):
    entries = manifest(variant)["entries"]
    model = build_model(variant)
    assert [(k, list(v.shape), str(v.dtype)) for k, v in model.state_dict().items()] == \
        [(k, shape, dtype) for k, shape, dtype in entries]


def test_forward_matches_official(variant, loaded_model):
    reference = forward_reference(variant)
    out = run_reference_forward(loaded_model, reference)
    for key, tolerance in TOLERANCES.items():
        assert out[key].shape == reference[key].shape, key
        np.testing.assert_allclose(out[key].numpy(), reference[key], rtol=0, atol=tolerance, err_msg=key)
    if variant == "b":
        for i, removed in enumerate(out["removed_indexes_s"]):
            assert set(removed.numpy().ravel().tolist()) == set(reference[f"removed_indexes_s_{i}"].ravel().astype(int))
    else:
        probs = torch.cat(out["probs_active"], dim=1).numpy().ravel()
        np.testing.assert_allclose(probs, reference["probs_active"], rtol=0, atol=1e-5)
        assert out["active_blocks"] == reference["active_blocks"].tolist()


def test_zeroed_pfi_scalars_change_the_output(variant, loaded_model):
    reference = forward_reference(variant)
    before = run_reference_forward(loaded_model, reference)["offset_map"]
    model = build_model(variant)
    model.load_state_dict(loaded_model.state_dict())
    with torch.no_grad():
        for name, parameter in model.named_parameters():
            if ".weight_x_" in name or ".weight_z_" in name:
                parameter.zero_()
    after = run_reference_forward(model, reference)["offset_map"]
    assert (before - after).abs().max() > 1e-4


@pytest.mark.slow
def test_prompt_free_model_loads_base_checkpoint(variant, tmp_path):
    base = {k: v for k, v in filled_state_dict(variant).items() if not any(p in k for p in PROMPT_KEY_PARTS)}
    path = tmp_path / "base.pth.tar"
    torch.save({"net": base}, path)
    model = build_model(variant, pfi=False, pip=False, dvp=False)
    load_checkpoint(model, path)
    out = run_reference_forward(model, forward_reference(variant))
    assert torch.isfinite(out["pred_boxes"]).all()
    with pytest.raises(CheckpointMismatchError, match="missing keys"):
        load_checkpoint(build_model(variant), path)


def test_pfi_without_prompters_runs_on_patch_embeddings():
    model = build_model("t", pip=False, dvp=False)
    assert not hasattr(model.backbone, "illumination_prompter")
    out = model(torch.randn(1, 3, 128, 128), torch.randn(1, 3, 256, 256))
    assert out["score_map"].shape == (1, 1, 16, 16)
    with pytest.raises(ValueError, match="needs pfi=True"):
        build_model("t", pfi=False)


def test_mine_network_is_optional(tmp_path):
    path = write_official_checkpoint(tmp_path / "t.pth.tar", filled_state_dict("t"))
    model = build_model("t", mine=False)
    load_checkpoint(model, path)
    assert not any(k.startswith("global_stat_x") for k in model.state_dict())


def test_checkpoint_without_mine_loads_into_a_model_with_mine(tmp_path):
    """Inference checkpoints (the bundled one) leave MINE out; build_model("t") still takes them."""
    weights = {k: v for k, v in filled_state_dict("t").items() if not k.startswith("global_stat_x")}
    path = write_official_checkpoint(tmp_path / "t_no_mine.pth.tar", weights)
    model = build_model("t")
    mine_before = {k: v.clone() for k, v in model.state_dict().items() if k.startswith("global_stat_x")}
    load_checkpoint(model, path)
    state = model.state_dict()
    assert all(torch.equal(state[k], weights[k]) for k in weights)
    assert mine_before and all(torch.equal(state[k], v) for k, v in mine_before.items())
    del weights["backbone.norm.weight"]   # a missing inference weight is still an error
    with pytest.raises(CheckpointMismatchError, match="1 missing keys: backbone.norm.weight"):
        load_checkpoint(build_model("t"), write_official_checkpoint(tmp_path / "broken.pth.tar", weights))


def test_bundled_checkpoint_loads_into_build_model_t():
    from dptracker_core.assets import bundled_checkpoint
    model = build_model("t")
    load_checkpoint(model, bundled_checkpoint("t"))
    out = model(torch.zeros(1, 3, 128, 128), torch.zeros(1, 3, 256, 256))
    assert torch.isfinite(out["score_map"]).all()


def test_rebuild_script_stores_the_bundled_models_tracker_settings():
    """tools/train_bundled_model.sh's last export writes the settings the shipped file carries."""
    from dptracker_core.assets import bundled_checkpoint
    from dptracker_core.tracker import stored_tracker_settings, tracker_settings_from_flat
    script = (pathlib.Path(__file__).resolve().parent.parent / "tools" / "train_bundled_model.sh").read_text()
    exported = ast.literal_eval(re.findall(r'"(\{[^"]*\})"', script.split('export_weights "$RESULT"')[-1])[0])
    assert tracker_settings_from_flat(exported) == stored_tracker_settings(bundled_checkpoint("t"))


def test_parameter_counts_match_official(variant):
    counts = parameter_counts(build_model(variant))
    assert counts["total"]["numel"] == manifest(variant)["numel_parameters"]
    assert counts["total"]["hook_counted"] < counts["total"]["numel"]


def loop_deform_conv(x, offset, weight, bias, stride, padding):
    """Direct per-output, per-tap bilinear sampling, in float64."""
    x, offset, weight, bias = (t.double().numpy() for t in (x, offset, weight, bias))
    n, channels, height, width = x.shape
    out_channels, _, kh, kw = weight.shape
    out_h, out_w = offset.shape[-2:]

    def pixel(b, c, yy, xx):
        return x[b, c, yy, xx] if 0 <= yy < height and 0 <= xx < width else 0.0

    def bilinear(b, c, y, xpos):
        if y <= -1 or y >= height or xpos <= -1 or xpos >= width:
            return 0.0
        y0, x0 = math.floor(y), math.floor(xpos)
        ly, lx = y - y0, xpos - x0
        return ((1 - ly) * (1 - lx) * pixel(b, c, y0, x0) + (1 - ly) * lx * pixel(b, c, y0, x0 + 1)
                + ly * (1 - lx) * pixel(b, c, y0 + 1, x0) + ly * lx * pixel(b, c, y0 + 1, x0 + 1))

    out = np.zeros((n, out_channels, out_h, out_w))
    for b in range(n):
        for oy in range(out_h):
            for ox in range(out_w):
                column = np.zeros((channels, kh, kw))
                for i in range(kh):
                    for j in range(kw):
                        tap = i * kw + j
                        y = oy * stride - padding + i + offset[b, 2 * tap, oy, ox]
                        xpos = ox * stride - padding + j + offset[b, 2 * tap + 1, oy, ox]
                        for c in range(channels):
                            column[c, i, j] = bilinear(b, c, y, xpos)
                out[b, :, oy, ox] = np.tensordot(weight, column, axes=([1, 2, 3], [0, 1, 2])) + bias
    return out


@pytest.mark.parametrize("kernel,stride,padding", [(4, 4, 0), (3, 2, 1)])
def test_deform_conv_matches_loop_reference(kernel, stride, padding):
    generator = torch.Generator().manual_seed(3)
    x = torch.randn(2, 3, 9, 10, generator=generator)
    out_h = (9 + 2 * padding - kernel) // stride + 1
    out_w = (10 + 2 * padding - kernel) // stride + 1
    # Offsets up to +-6 px push many taps partly or wholly outside the input.
    offset = torch.randn(2, 2 * kernel * kernel, out_h, out_w, generator=generator) * 3.0
    offset[0, 0, 0, 0] = -7.5
    offset[1, 1, -1, -1] = 11.0
    weight = torch.randn(5, 3, kernel, kernel, generator=generator)
    bias = torch.randn(5, generator=generator)
    ours = deform_conv2d(x, offset, weight, bias, stride=stride, padding=padding)
    # grid_sample's coordinate normalisation round trip costs ~1e-6 px: 2e-5 on these sums of 27-48 products.
    np.testing.assert_allclose(ours.numpy(), loop_deform_conv(x, offset, weight, bias, stride, padding),
                               rtol=0, atol=2e-5)


@pytest.mark.parametrize("peak", [(0, 0), (15, 15), (0, 9), (7, 15), None])
def test_head_at_peak_equals_full_maps(variant, peak):
    """Size and offset computed over the peak's receptive field only give the full maps' box,
    also at the grid's corners and edges (where the full maps' zero padding matters)."""
    from dptracker_core.model.head import box_at_peak, hann_window
    torch.manual_seed(0)
    model = build_model(variant)
    tokens = torch.randn(2, 256, model.config.embed_dim)
    window = hann_window(16)
    if peak is not None:   # a window that puts the peak on this cell
        window = torch.full((1, 1, 16, 16), 1e-3)
        window[..., peak[0], peak[1]] = 1.0
    # float64: the same function (1e-4 px of the 256 px crop, with room to spare); float32: the
    # window's convolutions sum in another order than the full map's, a rounding-level difference.
    for dtype, tolerance_px in ((torch.float64, 1e-9), (torch.float32, 1e-3)):
        head = model.box_head.to(dtype)
        with torch.no_grad():
            full = head(tokens.to(dtype))
            at_peak = head.peak(tokens.to(dtype), window.to(dtype))
        expected = box_at_peak(full["score_map"] * window.to(dtype), full["size_map"], full["offset_map"])
        assert torch.equal(at_peak.score_map, full["score_map"])
        assert (at_peak.box - expected).abs().max().item() * 256 < tolerance_px


@pytest.mark.parametrize("template_shape,search_shape", [
    ((1, 3, 112, 112), (1, 3, 256, 256)),
    ((1, 3, 128, 128), (1, 1, 256, 256)),
    ((1, 3, 128, 128), (1, 3, 256, 320)),
])
def test_wrong_input_shape_is_refused(template_shape, search_shape):
    with pytest.raises(ModelInputError, match=r"must have shape \(N, 3"):
        build_model("t")(torch.zeros(template_shape), torch.zeros(search_shape))


def test_integer_input_is_refused():
    with pytest.raises(ModelInputError, match="floating-point"):
        build_model("t")(torch.zeros(1, 3, 128, 128, dtype=torch.uint8), torch.zeros(1, 3, 256, 256))


def test_b_checkpoint_into_t_model_names_the_right_variant(tmp_path):
    path = write_official_checkpoint(tmp_path / "b.pth.tar", filled_state_dict("b"))
    with pytest.raises(CheckpointMismatchError) as error:
        load_checkpoint(build_model("t"), path)
    message = str(error.value)
    assert str(path) in message and "DPTracker-T" in message
    assert "shape mismatch backbone.pos_embed_z: model expects [1, 64, 192], file has [1, 64, 768]" in message
    assert "the keys fit build_model('b')" in message


def test_truncated_checkpoint_gives_one_line(tmp_path):
    full = write_official_checkpoint(tmp_path / "full.pth.tar", filled_state_dict("t"))
    truncated = tmp_path / "truncated.pth.tar"
    truncated.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    for path in (truncated, tmp_path / "missing.pth"):
        with pytest.raises(CheckpointError) as error:
            load_checkpoint(build_model("t"), path)
        assert "\n" not in str(error.value) and str(path) in str(error.value)
    text = tmp_path / "notes.txt"
    text.write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load_checkpoint(build_model("t"), text)


class CodeRunningPayload:
    marker = None

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


# The crafted pickle uses protocol 4; torch's safe loader warns about it before it refuses the file.
@pytest.mark.filterwarnings("ignore:Detected pickle protocol 4:UserWarning")
def test_pickle_that_calls_code_is_refused(tmp_path):
    marker = tmp_path / "payload_ran"
    CodeRunningPayload.marker = str(marker)
    path = tmp_path / "evil.pth.tar"
    torch.save({"net": filled_state_dict("t"), "settings": CodeRunningPayload()}, path, pickle_protocol=2)
    with pytest.raises(UnsafeCheckpointError, match="posix.mkdir"):
        load_checkpoint(build_model("t"), path)
    assert not marker.exists()
    raw = tmp_path / "evil.pkl"
    raw.write_bytes(pickle.dumps(CodeRunningPayload()))
    with pytest.raises(CheckpointError):
        load_checkpoint(build_model("t"), raw)
    assert not marker.exists()


def test_bare_reference_to_a_foreign_function_is_refused(tmp_path):
    path = tmp_path / "reference.pth.tar"
    torch.save({"net": filled_state_dict("t"), "hook": os.system}, path, pickle_protocol=2)
    with pytest.raises(UnsafeCheckpointError, match="posix.system"):
        load_checkpoint(build_model("t"), path)


def test_polyphase_upsample_equals_the_transposed_conv():
    """The pyramid's upsampling, computed as a 3x3 depthwise conv + pixel shuffle, is the official
    ConvTranspose2d (same weights, same state-dict key), also at the borders and for odd sizes."""
    from dptracker_core.model.prompters import Upsample
    torch.manual_seed(1)
    upsample = Upsample(3)
    torch.nn.init.normal_(upsample.conv_transpose.weight)
    for height, width in ((8, 8), (5, 7), (64, 64)):
        x = torch.randn(2, 3, height, width)
        expected = upsample.conv_transpose(x)
        assert upsample(x).shape == expected.shape == (2, 3, 2 * height, 2 * width)
        assert (upsample(x) - expected).abs().max().item() < 5e-6
