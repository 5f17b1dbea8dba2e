import logging

import numpy as np
import pytest

from gnfactor_policy.config import TeacherConfig
from gnfactor_policy.teacher import (
    CachedTeacher,
    StableDiffusionVAETeacher,
    TeacherError,
    build_teacher,
)

from synthetic import tiny_vae_dir


def test_sd_vae_teacher_from_a_local_directory(tmp_path):
    tiny_vae_dir(tmp_path)
    t = StableDiffusionVAETeacher(str(tmp_path), image_size=32)
    rgb = np.random.default_rng(0).integers(0, 255, (12, 20, 3), dtype=np.uint8)
    f = t.features(rgb)
    assert (
        f.shape == (16, 12, 20) and f.dtype == np.float16
    )  # first decoder block width, pixel-aligned
    assert np.isfinite(f).all() and f.std() > 0


def test_features_are_computed_once_per_image(tmp_path):
    class Counting:
        name, channels, calls = 'count', 2, 0

        def features(self, rgb):
            Counting.calls += 1
            return np.full((2,) + rgb.shape[:2], rgb.mean(), np.float16)

    rgb = np.zeros((4, 4, 3), np.uint8)
    c = CachedTeacher(Counting(), str(tmp_path / 'cache'))
    c.features(rgb)
    c.features(rgb)
    CachedTeacher(Counting(), str(tmp_path / 'cache')).features(rgb)  # from disk
    assert Counting.calls == 1
    c.features(rgb + 1)
    assert Counting.calls == 2


def test_no_teacher_is_logged_and_a_missing_one_is_an_error(tmp_path, caplog):
    caplog.set_level(logging.WARNING)
    assert build_teacher(TeacherConfig(kind='none')) is None
    assert 'feature loss is switched off' in caplog.text
    with pytest.raises(TeacherError, match='cannot load the teacher .*teacher.path: no Autoenc'):
        build_teacher(TeacherConfig(kind='sd_vae', path=str(tmp_path / 'missing')))
