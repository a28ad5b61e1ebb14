"""dptracker_core.eval.gone_scenes: the target is absent for a span of frames and comes back elsewhere."""
import cv2
import numpy as np
import pytest

from dptracker_core.data.real_scenes import ImageLibrary, SceneConfig, SceneSequence
from dptracker_core.eval.gone_scenes import GoneScene, _search_region

ABSENT = (3, 4)


@pytest.fixture
def library(tmp_path):
    rng = np.random.default_rng(0)
    (tmp_path / "photos").mkdir()
    blocks = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)   # 5 px blocks: a region is a pattern of its own
    cv2.imwrite(str(tmp_path / "photos" / "blocks.png"), cv2.resize(blocks, (400, 300), interpolation=cv2.INTER_NEAREST))
    (tmp_path / "plain").mkdir()
    cv2.imwrite(str(tmp_path / "plain" / "blue.png"), np.full((300, 400, 3), (255, 0, 0), np.uint8))   # BGR
    (tmp_path / "stamps").mkdir()
    red = np.zeros((60, 90, 4), np.uint8)
    cv2.ellipse(red, (45, 30), (41, 26), 0, 0, 360, (0, 0, 255, 255), -1)   # BGRA
    cv2.imwrite(str(tmp_path / "stamps" / "red.png"), red)
    return lambda backgrounds: ImageLibrary.from_patterns(tmp_path, [backgrounds], ["stamps/*.png"])


def _config(paste_probability):
    return SceneConfig(width=160, height=120, num_frames=12, light_levels=("day",), light_weights=(1.0,),
                       paste_probability=paste_probability, distractor_probability=0.0, occluder_probability=0.0,
                       target_size=(10.0, 16.0))


def _outside_search_region(scene):
    x0, y0, x1, y1 = _search_region(scene.boxes[scene.vanish_frame - 1])
    x, y, w, h = scene.boxes[scene.return_frame]
    return x >= x1 or x + w <= x0 or y >= y1 or y + h <= y0


def _red(frame):
    return (frame[..., 0] > 150) & (frame[..., 2] < 100)


@pytest.mark.parametrize("seed", range(3))
def test_a_cutout_is_absent_for_the_span_and_comes_back_outside_the_search_region(library, seed):
    lib = library("plain/*")
    scene = GoneScene(lib, _config(1.0), seed, absent_frames=ABSENT)
    planned = SceneSequence(lib, _config(1.0), seed)
    vanish, back = scene.vanish_frame, scene.return_frame
    assert 1 <= vanish and ABSENT[0] <= back - vanish <= ABSENT[1] and back < len(scene)
    assert np.all(scene.boxes[vanish:back] == 0) and not scene.visible[vanish:back].any()
    sizes = np.delete(scene.boxes, np.s_[vanish:back], axis=0)[:, 2:]
    assert np.all(sizes > 0) and scene.visible[back:].all()
    assert np.array_equal(scene.frame(vanish - 1), planned.frame(vanish - 1))   # the same scene until then
    assert all(not _red(scene.frame(i)).any() for i in range(vanish, back))
    assert _outside_search_region(scene)
    ys, xs = np.nonzero(_red(scene.frame(back)))
    x, y, w, h = scene.boxes[back]
    assert len(xs) and x <= xs.mean() <= x + w and y <= ys.mean() <= y + h


def test_a_photo_region_is_absent_for_the_span_and_comes_back_elsewhere(library):
    lib = library("photos/*")
    scene = GoneScene(lib, _config(0.0), 0, absent_frames=ABSENT)
    planned = SceneSequence(lib, _config(0.0), 0)
    assert not scene.target_is_cutout
    vanish, back = scene.vanish_frame, scene.return_frame
    assert np.all(scene.boxes[vanish:back] == 0) and _outside_search_region(scene)

    def inside(frame, box):
        """The middle 60 % of ``box`` (clear of the pasted region's feathered edge), resized to 24 x 24."""
        centre, half = box[:2] + box[2:] / 2, 0.3 * box[2:]
        (x0, y0), (x1, y1) = np.round(centre - half).astype(int), np.round(centre + half).astype(int)
        return cv2.resize(frame[y0:y1, x0:x1], (24, 24)).astype(np.float32)

    def correlation(a, b):
        a, b = a - a.mean(), b - b.mean()
        return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))

    def where_planned(i):
        return inside(planned.frame(i), planned.boxes[i])

    assert correlation(inside(scene.frame(vanish), planned.boxes[vanish]), where_planned(vanish)) < 0.3   # inpainted
    assert correlation(inside(scene.frame(back), planned.boxes[back]), where_planned(back)) < 0.3
    assert correlation(inside(scene.frame(back), scene.boxes[back]), where_planned(back)) > 0.8      # moved there


def test_a_gone_scene_is_deterministic_for_its_seed(library):
    lib = library("photos/*")
    a, b, c = (GoneScene(lib, _config(0.7), seed, absent_frames=ABSENT) for seed in (5, 5, 6))
    assert np.array_equal(a.boxes, b.boxes) and (a.vanish_frame, a.return_frame) == (b.vanish_frame, b.return_frame)
    assert np.array_equal(a.frame(a.return_frame), b.frame(b.return_frame))
    assert not np.array_equal(a.boxes, c.boxes)


def test_too_few_frames_for_the_span_are_refused(library):
    with pytest.raises(ValueError, match="no room for"):
        GoneScene(library("plain/*"), _config(1.0), 0, absent_frames=(10, 10))
