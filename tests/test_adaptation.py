"""RNN-adaptive through the real node graph: a model whose layer-height prediction is off by
1 mm is fine-tuned on layer 0 by the model adapter, the new version is announced, and the
prediction node and the controller use it from the first period of layer 1."""
import json
import os

import pytest
import torch

pytest.importorskip('rclpy')
from test_graph_build import check_commands, read_bag, run_build  # noqa: E402

from waam_model.core.io import load_model, save_model  # noqa: E402
from waam_model.defaults import DEFAULT_RNN, resolve  # noqa: E402

# m added to the shipped model's layer-height prediction: large against the model's own
# error on a cold 2-layer wall (the shipped model, trained on walls up to 12 layers, is
# ~0.3 mm low on layer 0 and ~0.15 mm low on layer 1 in process), so what is checked is
# the adapter removing an offset, whatever the shipped model's own bias
OFFSET = 0.001


@pytest.fixture(scope='module')
def adaptive(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('adaptive')
    model, meta = load_model(resolve('', DEFAULT_RNN))
    with torch.no_grad():
        model.out.bias[0] += OFFSET / float(model.y_std[0])
    path = save_model(model, str(tmp / 'off_by_half_mm'), {'version': 1})
    # a light regularisation, so that one layer shows the offset going: the shipped
    # lambda = 200 (chosen on the plant panel for control) takes well under 1 % of such an
    # offset per layer (RESULTS, the plant panel)
    from test_faults import params_dir
    params = params_dir(tmp, 'waam_model', 'model_adapter', regularisation=0.01)
    # a long wait for each prediction: what is checked is which version predicts, not how
    # fast the prediction node answers on a loaded machine (a late one falls back)
    params_dir(tmp, 'waam_controller', 'geometry_controller', prediction_timeout=1.0)
    result, out, _ = run_build(tmp, 'rnn_adaptive', layers=2, dwell=5.0,
                               extra=['--model', str(path), '--params-dir', params])
    return result, out, str(path)


def test_fine_tuned_version_is_active_from_the_next_layer(adaptive):
    result, out, _ = adaptive
    assert result['success'], result['message']
    topics = read_bag(result['bag'])
    check_commands(topics, 'rnn_adaptive')
    steps = [m for _, m in topics['/control_step']]
    assert {m.model_version for m in steps if m.layer == 0} == {1}
    assert {m.model_version for m in steps if m.layer == 1} == {2}
    assert [m.version for _, m in topics['/model_update']] == [2]
    preds = [m for _, m in topics['/prediction'] if m.layer == 1]
    assert preds and all(p.model_version == 2 for p in preds)
    meta = json.load(open(os.path.join(out, 'models', 'model_v0002.json')))
    assert meta['parent_version'] == 1 and meta['finetuned_on_layers'] == [0]
    assert meta['finetune_scope'] == 'offset'
    assert meta['metrics']['holdout_mse_new'] < meta['metrics']['holdout_mse_old']


def test_fine_tuning_removes_most_of_the_prediction_offset(adaptive):
    """Layer 0 is predicted 1 mm too high. On layer 1 (a different layer: 5 s of dwell,
    on top of layer 0) the version fitted on layer 0 predicts the recorded layer height
    with less than half the error of the version it replaced, and at least 0.4 mm better,
    on the same inputs."""
    import numpy as np
    from waam_model.conversions import record_to_sequence
    from waam_model.core.fastpath import OnlinePredictor
    result, out, first = adaptive
    records = {m.stats.layer: m for _, m in read_bag(result['bag'])['/layer_record']}
    assert sorted(records) == [0, 1]
    dh_err = []
    for layer, version in ((0, 1), (1, 1), (1, 2)):
        q = record_to_sequence(records[layer])
        path = os.path.join(out, 'models', 'model_v0002.pt') if version == 2 else first
        yhat = OnlinePredictor.from_model(load_model(path)[0]).simulate(q.u)
        dh_err.append(float(np.nanmean(np.abs(yhat[:, 0] - q.y[:, 0]))))
    recorded = [x['dh_prediction_mae'] for x in result['layers']]
    assert recorded[0] > 0.5 * OFFSET   # the offset shows in what the node predicted
    assert recorded[0] == pytest.approx(dh_err[0], abs=5e-5)   # the node predicted the same
    assert recorded[1] == pytest.approx(dh_err[2], abs=5e-5)
    assert dh_err[2] < 0.5 * dh_err[1], dh_err
    assert dh_err[1] - dh_err[2] > 0.4 * OFFSET, dh_err
