"""Real-photograph scene sequences (training data), the low-light pipeline, and the evaluation-only
distractor generator."""
import dataclasses
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from dptracker_core.data import lowlight
from dptracker_core.data.datasets import DatasetError
from dptracker_core.data.pairs import SamplingConfig, TrackingPairDataset
from dptracker_core.data.real_scenes import ImageLibrary, RealSceneDataset, SceneConfig, SceneSequence
from dptracker_core.data.registry import READERS, build_dataset
from dptracker_core.eval.distractor_scenes import DistractorScene, DistractorSceneConfig


def _photo(rng, colour=None):
    if colour is not None:
        return np.full((300, 400, 3), colour, np.uint8)
    low = cv2.resize(rng.uniform(0, 255, (8, 10, 3)).astype(np.float32), (400, 300), interpolation=cv2.INTER_CUBIC)
    return np.clip(low + rng.normal(0, 25, low.shape), 0, 255).astype(np.uint8)


def _cutout(colour, size=(60, 90)):
    rgba = np.zeros((*size, 4), np.uint8)
    cv2.ellipse(rgba, (size[1] // 2, size[0] // 2), (size[1] // 2 - 4, size[0] // 2 - 4), 0, 0, 360,
                (*colour, 255), -1)
    return rgba


@pytest.fixture
def image_root(tmp_path):
    rng = np.random.default_rng(0)
    (tmp_path / "photos").mkdir()
    for k in range(2):
        cv2.imwrite(str(tmp_path / "photos" / f"p{k}.jpg"), cv2.cvtColor(_photo(rng), cv2.COLOR_RGB2BGR))
    (tmp_path / "plain").mkdir()
    cv2.imwrite(str(tmp_path / "plain" / "blue.png"), cv2.cvtColor(_photo(rng, (0, 0, 255)), cv2.COLOR_RGB2BGR))
    (tmp_path / "stamps").mkdir()
    cv2.imwrite(str(tmp_path / "stamps" / "red.png"), cv2.cvtColor(_cutout((255, 0, 0)), cv2.COLOR_RGBA2BGRA))
    cv2.imwrite(str(tmp_path / "stamps" / "green.png"), cv2.cvtColor(_cutout((0, 255, 0), (40, 40)), cv2.COLOR_RGBA2BGRA))
    # Not a cut-out (no alpha): skipped.
    cv2.imwrite(str(tmp_path / "stamps" / "opaque.png"), _photo(rng))
    return tmp_path


def test_library_keeps_only_real_cutouts(image_root):
    library = ImageLibrary.from_patterns(image_root, ["photos/*"], ["stamps/*.png"])
    assert len(library.backgrounds) == 2 and len(library.objects) == 2
    assert all(o.shape[2] == 4 and (o[..., 3] > 127).any() for o in library.objects)
    # Cropped to the alpha: the ellipse (semi-axes 41 x 26 px) spans 2 * axis + 1 pixels.
    assert library.objects[1].shape[:2] == (53, 83)


def test_library_errors_name_the_path(image_root):
    with pytest.raises(DatasetError, match="no image root"):
        ImageLibrary.from_patterns(image_root / "nowhere", ["*"], ["*"])
    with pytest.raises(DatasetError, match=r"no objects images match \['stamps/\*.jpg'\]"):
        ImageLibrary.from_patterns(image_root, ["photos/*"], ["stamps/*.jpg"])


def test_sequence_is_deterministic_and_seed_dependent(image_root):
    library = ImageLibrary.from_patterns(image_root, ["photos/*"], ["stamps/*.png"])
    config = SceneConfig(width=160, height=120, num_frames=12, target_size=(14.0, 30.0))
    a, b, c = (SceneSequence(library, config, seed) for seed in (3, 3, 4))
    assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.frame(7), b.frame(7))
    assert not np.array_equal(a.boxes, c.boxes)
    assert a.frame(0).shape == (120, 160, 3) and a.frame(0).dtype == np.uint8


@pytest.mark.parametrize("seed", range(6))
def test_box_is_the_tight_box_of_the_rendered_cutout(image_root, seed):
    """A red cut-out over a plain blue photograph by day: the box equals the red pixels' extent."""
    library = ImageLibrary.from_patterns(image_root, ["plain/*"], ["stamps/red.png"])
    config = SceneConfig(width=320, height=240, num_frames=2, light_levels=("day",), light_weights=(1.0,),
                         paste_probability=1.0, distractor_probability=0.0, occluder_probability=0.0,
                         target_size=(30.0, 60.0))
    scene = SceneSequence(library, config, seed)
    frame = scene.frame(0).astype(int)
    red = (frame[..., 0] > 128) & (frame[..., 2] < 128)
    ys, xs = np.nonzero(red)
    assert len(xs) > 100
    x, y, w, h = scene.boxes[0]
    inside = (x >= 0) and (y >= 0) and (x + w <= 320) and (y + h <= 240)
    if inside:
        assert abs(xs.min() - x) <= 1.5 and abs(xs.max() + 1 - (x + w)) <= 1.5
        assert abs(ys.min() - y) <= 1.5 and abs(ys.max() + 1 - (y + h)) <= 1.5
        assert scene.visible[0]


def test_a_deforming_target_changes_its_aspect_ratio_and_nothing_else_of_the_scene(image_root):
    library = ImageLibrary.from_patterns(image_root, ["plain/*"], ["stamps/red.png"])
    rigid_config = SceneConfig(width=320, height=240, num_frames=40, light_levels=("day",), light_weights=(1.0,),
                               paste_probability=1.0, distractor_probability=0.0, occluder_probability=0.0,
                               target_size=(40.0, 60.0))
    rigid = SceneSequence(library, rigid_config, 5)
    deforming = SceneSequence(library, dataclasses.replace(rigid_config, deform_amplitude=0.4), 5)
    assert np.array_equal(rigid.cameras, deforming.cameras)
    np.testing.assert_allclose(deforming.boxes[:, :2] + deforming.boxes[:, 2:] / 2,
                               rigid.boxes[:, :2] + rigid.boxes[:, 2:] / 2, atol=1.0)   # same path
    # Relative to the rigid target's, the box's aspect ratio swings by far more than rounding.
    aspect_change = np.log(deforming.boxes[:, 2] / deforming.boxes[:, 3]) - np.log(rigid.boxes[:, 2] / rigid.boxes[:, 3])
    assert np.ptp(aspect_change) > 0.2
    # The box stays the tight box of the drawn cut-out (its hull polygon, stretched up to 1.5x: 2 px).
    frame = deforming.frame(20).astype(int)
    ys, xs = np.nonzero((frame[..., 0] > 128) & (frame[..., 2] < 128))
    x, y, w, h = deforming.boxes[20]
    assert abs(xs.min() - x) <= 2.0 and abs(xs.max() + 1 - (x + w)) <= 2.0
    assert abs(ys.min() - y) <= 2.0 and abs(ys.max() + 1 - (y + h)) <= 2.0


def test_distractor_aware_scenes_put_same_class_look_alikes_inside_the_search_region(tmp_path):
    rng = np.random.default_rng(1)
    (tmp_path / "photos").mkdir()
    cv2.imwrite(str(tmp_path / "photos" / "p.jpg"), cv2.cvtColor(_photo(rng), cv2.COLOR_RGB2BGR))
    for cls, colours in (("cats", ((255, 0, 0), (200, 40, 0))), ("cars", ((0, 255, 0), (0, 200, 40)))):
        (tmp_path / cls).mkdir()
        for k, colour in enumerate(colours):
            cv2.imwrite(str(tmp_path / cls / f"{k}.png"), cv2.cvtColor(_cutout(colour), cv2.COLOR_RGBA2BGRA))
    library = ImageLibrary.from_patterns(tmp_path, ["photos/*"], ["*/*.png"])
    assert library.object_classes == ["cars", "cars", "cats", "cats"]
    assert library.same_class(2) == [3] and library.same_class(0) == [1]
    config = SceneConfig(width=320, height=240, num_frames=2, paste_probability=1.0, distractor_probability=1.0,
                         occluder_probability=0.0, distractor_offset=(0.8, 2.0), same_class_probability=1.0)
    def offsets(config):
        """Each look-alike's first-frame distance from the target, in target box sizes."""
        for seed in range(12):
            scene = SceneSequence(library, config, seed)
            zoom = np.sqrt(abs(np.linalg.det(scene.cameras[0][:2, :2])))
            size = np.sqrt(np.prod(scene.boxes[0, 2:]))
            for mover in scene.distractors:
                assert library.object_classes[mover.index] == library.object_classes[scene.target.index]
                yield np.linalg.norm(mover.transforms[0, :2, 2] - scene.target.transforms[0, :2, 2]) * zoom / size

    # At most 2 sizes away, give or take the target's own first-frame scale change (up to 1.5x).
    near = list(offsets(config))
    assert len(near) >= 12 and max(near) < 3.0
    assert max(offsets(dataclasses.replace(config, distractor_offset=(1.5, 4.0)))) > 3.0


def test_region_targets_get_look_alike_patches_of_their_photograph_near_them(image_root):
    library = ImageLibrary.from_patterns(image_root, ["photos/*"], ["stamps/red.png"])
    config = SceneConfig(width=320, height=240, num_frames=2, light_levels=("day",), light_weights=(1.0,),
                         paste_probability=0.0, occluder_probability=0.0, target_size=(30.0, 40.0),
                         distractor_offset=(1.5, 2.5), region_look_alike_probability=1.0)
    placed = 0
    for seed in range(8):
        plain = SceneSequence(library, dataclasses.replace(config, region_look_alike_probability=0.0), seed)
        scene = SceneSequence(library, config, seed)
        assert not plain.region_look_alikes
        # Drawn last: the same scene otherwise, up to the background under the look-alikes.
        assert np.array_equal(plain.cameras, scene.cameras) and np.array_equal(plain.boxes, scene.boxes)
        changed = np.any(plain.background != scene.background, axis=2)
        (x0, y0), (x1, y1) = scene.region.min(0).astype(int), scene.region.max(0).astype(int)
        assert not changed[y0:y1, x0:x1].any()          # the target itself is untouched
        target = scene.background[y0:y1, x0:x1]
        size = np.sqrt((x1 - x0) * (y1 - y0))
        for corners in scene.region_look_alikes:
            placed += 1
            (px, py), (qx, qy) = corners.min(0).astype(int), corners.max(0).astype(int)
            assert 1.5 <= np.linalg.norm(corners.mean(0) - scene.region.mean(0)) / size <= 2.5 + 1e-6
            assert changed[py:qy, px:qx].mean() > 0.5
            changed[py:qy, px:qx] = False
            # The patch looks more like the target than what the photograph had there.
            before = cv2.matchTemplate(plain.background[py:qy, px:qx], target, cv2.TM_CCOEFF_NORMED).item()
            after = cv2.matchTemplate(scene.background[py:qy, px:qx], target, cv2.TM_CCOEFF_NORMED).item()
            assert after > before
        assert not changed.any()                         # nothing but the look-alikes was drawn
    assert placed >= 8


def test_night_is_darker_and_noisier_than_day():
    rng = np.random.default_rng(1)
    low = rng.uniform(60, 200, (6, 8, 3)).astype(np.float32)
    image = np.clip(cv2.resize(low, (160, 120), interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8)
    day = lowlight.sample_params(np.random.default_rng(2), "day")
    night = lowlight.LowLightParams("night", cast=lowlight.LIGHT_COLOURS["sodium"], ambient=0.1,
                                    photons_at_white=200, read_noise=4, target_mean=0.02, jpeg_quality=90)
    day_frames = [lowlight.render(image, day, np.random.default_rng(k)).astype(float) for k in range(2)]
    night_frames = [lowlight.render(image, night, np.random.default_rng(k)).astype(float) for k in range(2)]
    assert np.abs(day_frames[0] - image).mean() < 6          # day: about the photograph
    assert night_frames[0].mean() < 0.6 * day_frames[0].mean()
    assert np.std(night_frames[0] - night_frames[1]) > 2 * np.std(day_frames[0] - day_frames[1])
    # Sodium light: red above blue.
    assert night_frames[0][..., 0].mean() > 1.3 * night_frames[0][..., 2].mean()


def test_light_pools_brighten_where_the_lamp_is():
    pools = lowlight.light_pools((50, 80), np.array([[20.0, 25.0]]), np.array([8.0]), np.array([3.0]), 0.1)
    assert pools[25, 20] == pytest.approx(3.1, rel=1e-3) and pools[25, 79] == pytest.approx(0.1, abs=1e-3)


def test_real_scenes_make_training_pairs(image_root):
    dataset = build_dataset("real_scenes", root=str(image_root), backgrounds=["photos/*"], objects=["stamps/*.png"],
                            num_sequences=50, scene={"width": 320, "height": 240, "num_frames": 30})
    assert READERS["real_scenes"] is RealSceneDataset and len(dataset) == 50
    pairs = TrackingPairDataset([dataset], sampling=SamplingConfig(samples_per_epoch=4, max_gap=20), seed=1)
    sample = pairs[0]
    assert sample["template_images"].shape == (3, 128, 128) and sample["search_images"].shape == (3, 256, 256)
    cx, cy = (sample["search_anno"][:2] + sample["search_anno"][2:] / 2).tolist()
    assert 0.2 < cx < 0.8 and 0.2 < cy < 0.8    # the search crop is centred near the target (jitter 3)


def test_distractor_scenes_are_deterministic_and_have_the_target_in_its_box():
    config = DistractorSceneConfig(seed=5, num_frames=20, noise_sigma=0.0)
    a, b = DistractorScene(config), DistractorScene(config)
    assert np.array_equal(a.frame(10), b.frame(10)) and np.array_equal(a.boxes, b.boxes)
    box = a.boxes[10]
    centre = (box[:2] + box[2:] / 2).astype(int)
    # The box's centre shows the target's texture, not the background it was drawn over.
    flicker = a.flicker[10]
    assert np.abs(a.frame(10)[centre[1], centre[0]] - a.background[centre[1], centre[0]] * flicker).max() > 1


def test_training_never_imports_the_evaluation_generator():
    code = ("import sys, dptracker_core.train.trainer, dptracker_core.data.registry; "
            "assert 'dptracker_core.eval.distractor_scenes' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_training_refuses_evaluation_media(image_root):
    """Held-out and validation photographs and held-out stamp categories never reach a training set."""
    held_out = image_root / "lomiri-wallpapers-20.04" / "usr" / "share" / "backgrounds"
    held_out.mkdir(parents=True)
    shutil.copy(image_root / "photos" / "p0.jpg", held_out / "a.jpg")
    people = image_root / "tuxpaint-stamps-default" / "usr" / "share" / "tuxpaint" / "stamps" / "people"
    people.mkdir(parents=True)
    shutil.copy(image_root / "stamps" / "red.png", people / "red.png")
    assert len(RealSceneDataset(image_root, ["photos/*"], ["stamps/*.png"], num_sequences=2)) == 2
    with pytest.raises(DatasetError, match="lomiri-wallpapers-20.04/usr/share/backgrounds/a.jpg"):
        RealSceneDataset(image_root, ["*/usr/share/backgrounds/*", "photos/*"], ["stamps/*.png"])
    with pytest.raises(DatasetError, match="evaluation media"):
        RealSceneDataset(image_root, ["photos/*"], ["**/*.png"])
    # Evaluation itself reads them through the library.
    assert len(ImageLibrary.from_patterns(image_root, ["lomiri-wallpapers-20.04/**/*.jpg"], ["stamps/*.png"]).backgrounds) == 1
