"""Auto4D: one size per track, every frame refined once from its own window, batching invariance."""

import dataclasses

import numpy as np
import torch

from labelformer_core.refinement.auto4d import Auto4D, Auto4DConfig
from labelformer_core.refinement.batch import centred_windows, collate, even_per_frame
from tests.labelformer_core.refinement.test_labelformer import TINY, synthetic_track

CFG = Auto4DConfig(window=4, d_model=32, points=TINY.points)


def _random(model: torch.nn.Module) -> torch.nn.Module:
    torch.manual_seed(0)
    for p in model.parameters():
        p.data.normal_(0, 0.1)
    return model.eval()


def test_centred_windows_cover_every_frame_exactly_once():
    for t, w in ((1, 10), (7, 10), (30, 10), (12, 5), (150, 101)):
        idx, inside, c = centred_windows(t, w)
        assert idx.shape == (t, w) and torch.equal(idx[:, c], torch.arange(t))  # frame i is window i's centre
        assert int(inside[:, c].sum()) == t
        assert (idx[inside] == (torch.arange(t)[:, None] + torch.arange(w) - c)[inside]).all()


def test_size_is_shared_and_frames_only_see_their_window():
    model = _random(Auto4D(CFG))
    rng = np.random.default_rng(0)
    init, pts, _ = synthetic_track(9, rng)
    with torch.no_grad():
        out = model(collate([init], [pts])).boxes[0]
        assert torch.allclose(out[:, 3], out[0, 3]) and torch.allclose(out[:, 4], out[0, 4])
        size_only = model(collate([init], [pts]), size_only=True).boxes[0]
        torch.testing.assert_close(size_only[:, 3:5], out[:, 3:5])
        torch.testing.assert_close(
            size_only[:, [0, 1, 6]], torch.as_tensor(init[:, [0, 1, 6]], dtype=torch.float32)
        )
        # window 4 centred at position 2: frame i sees frames i-2 .. i+1, so frame 8's box moves frames 7 and 8 only
        moved = init.copy()
        moved[8, 1] += 2.0
        out2 = model(collate([moved], [pts])).boxes[0]
        size_change = out2[0, 3] - out[0, 3]
        assert abs(float(size_change)) > 0  # the size branch sees the whole track
        torch.testing.assert_close(out2[:7, [0, 1, 6]], out[:7, [0, 1, 6]])
        assert not torch.allclose(out2[7, [0, 1, 6]], out[7, [0, 1, 6]])


def test_batched_equals_alone():
    model = _random(Auto4D(dataclasses.replace(CFG, window=10)))
    rng = np.random.default_rng(1)
    tracks = [synthetic_track(m, rng) for m in (11, 2, 6)]
    with torch.no_grad():
        together = model(collate([t[0] for t in tracks], [t[1] for t in tracks])).boxes
        for i, (init, pts, _) in enumerate(tracks):
            torch.testing.assert_close(
                together[i, : len(init)], model(collate([init], [pts])).boxes[0], atol=1e-5, rtol=0
            )


def test_even_per_frame_keeps_evenly_spread_points_of_dense_frames_only():
    slot = torch.tensor([0, 0, 0, 0, 1, 1, 2])
    assert even_per_frame(slot, 2).tolist() == [1, 3, 4, 5, 6]  # frame 0: one of every two
    assert even_per_frame(slot, 0).tolist() == list(range(7))  # 0: every point
    assert even_per_frame(torch.tensor([3, 1, 3, 1, 3]), 1).tolist() == [3, 4]  # stored order, any slot order
    assert even_per_frame(torch.tensor([], dtype=torch.long), 4).tolist() == []


def test_the_point_cap_changes_only_frames_denser_than_it():
    rng = np.random.default_rng(2)
    init, pts, _ = synthetic_track(6, rng)
    densest = max(len(p) for p in pts)
    capped = _random(Auto4D(dataclasses.replace(CFG, max_points_per_frame=densest)))
    uncapped = _random(Auto4D(CFG))
    sparse = _random(Auto4D(dataclasses.replace(CFG, max_points_per_frame=2)))
    with torch.no_grad():
        batch = collate([init], [pts])
        torch.testing.assert_close(capped(batch).boxes, uncapped(batch).boxes)
        assert not torch.allclose(sparse(batch).boxes, uncapped(batch).boxes)
