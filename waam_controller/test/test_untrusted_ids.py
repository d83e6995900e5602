"""Build ids come in messages: the recorder's bag folder stays inside bag_path."""
import os

import pytest

pytest.importorskip('rclpy')
from waam_controller.bag_recorder import build_bag_path  # noqa: E402


@pytest.mark.parametrize('build_id', ['../escaped_bag', '/tmp/absolute', '..', '', 'a/b/../../c',
                                      'x' * 500, 'ok-id_1.2'])
def test_bag_folder_is_inside_the_root(tmp_path, build_id):
    root = tmp_path / 'bags'
    root.mkdir()
    path = build_bag_path(str(root), build_id)
    assert os.path.dirname(os.path.abspath(path)) == str(root)
    assert len(os.path.basename(path)) <= 110 and not os.path.exists(path)


def test_an_existing_folder_gets_a_new_name(tmp_path):
    (tmp_path / 'b1').mkdir()
    (tmp_path / 'b1-2').mkdir()
    assert build_bag_path(str(tmp_path), 'b1') == str(tmp_path / 'b1-3')
