"""BEV plots: a whole sweep with every box, and track close-ups, written as PNGs."""

from labelformer_core.evaluation.plots import plot_scene_bev, plot_tracks_bev
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.sim import simulate_snippet


def test_scene_and_track_plots_of_a_simulated_log(tmp_path):
    root = tmp_path / "logs"
    simulate_snippet(str(root), "tiny", 1, duration_s=0.4)
    (log_id,) = list_logs(str(root))
    assert len(AV2Log.open(str(root), log_id).annotations().ego_boxes) > 0
    # the truth doubles as a label set here: every vehicle drawn twice, in two styles
    scene = plot_scene_bev(str(root), {"refined": str(root)}, log_id, tmp_path / "plots" / "scene.png")
    tracks = plot_tracks_bev(str(root), {"refined": str(root)}, log_id, tmp_path / "plots" / "tracks.png")
    for png in (scene, tracks):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_scene_plot_of_a_sweep_far_from_every_point(tmp_path):
    root = tmp_path / "logs"
    simulate_snippet(str(root), "tiny", 2, duration_s=0.4)
    (log_id,) = list_logs(str(root))
    far = (1000.0, 1100.0, 1000.0, 1100.0)  # no point, no box in view: still a picture
    png = plot_scene_bev(str(root), {}, log_id, tmp_path / "empty.png", extent_m=far)
    assert png.read_bytes()[:4] == b"\x89PNG"
