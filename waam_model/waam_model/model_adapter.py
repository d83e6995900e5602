"""Model adapter node: the between-layer fine-tuning service (Section II.F of the paper).

Keeps the layer records of the current build, and on `fine_tune` fine-tunes the active model
on the last N layers with L = ||yhat - y||^2 + lambda ||theta - theta_i||^2, theta being the
output offset by default (`scope`), the output layer or every weight. An update that predicts a held-out part of
the layer worse than the model it replaces is rejected (the old version stays active, the
reason is logged and returned), and so is one whose input sensitivities (the Jacobian the
controller acts on) change sign or leave a factor `max_sensitivity_ratio` of the initial,
offline-trained model's (`waam_model.core.finetune`). Every accepted version is written
to `version_dir` and announced on `model_update` (latched); the prediction node switches to
it between layers. Runs in its own process, so fine-tuning never delays the control tick.
"""
import datetime
import math
import os

from rclpy.node import Node
import torch
from waam_common import qos
from waam_common.frames import MODEL_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_interfaces.msg import LayerRecord, ModelInfo
from waam_interfaces.srv import FineTune

from waam_model.conversions import record_to_sequence
from waam_model.core.context import derive_context
from waam_model.core.dataset import check_physical
from waam_model.core.finetune import finetune, SCOPES
from waam_model.core.io import load_model, ModelFileError, save_model
from waam_model.defaults import DEFAULT_RNN, resolve
from waam_model.rnn_prediction import model_info

#: periods a layer record may hold: a 10 m path at 2 mm/s (the plan's and the box's limits)
MAX_RECORD_SAMPLES = 50000
#: layer records kept for the context and the fine-tuning (the oldest go first)
MAX_RECORDS = 64

PARAMS = [
    Param('model_path', '', 'initial model file; "": the shipped size-16 RNN'),
    Param('version_dir', 'runs/models', 'folder where every fine-tuned version is kept'),
    Param('n_layers', 2, 'how many most recent layers to fine-tune on', 1, 100),
    Param('scope', 'offset', 'what fine-tuning changes: "offset" (the output offset d of '
          'y = C x + d), "output" (C and d) or "all" (every weight)', choices=SCOPES),
    Param('regularisation', 200.0, 'lambda of ||theta - theta_i||^2', 0.0, 1e6),
    Param('epochs', 150, 'Adam steps per fine-tuning', 1, 100000),
    Param('learning_rate', 0.003, 'Adam learning rate', 1e-6, 1.0),
    Param('holdout_fraction', 0.25, 'fraction at the end of each layer held out for the '
          'acceptance test', 0.05, 0.9),
    Param('max_sensitivity_ratio', 2.0, 'reject a version whose median input Jacobian over the '
          'layer differs in sign from the initial model\'s or by more than this factor (0: off)',
          0.0, 100.0),
    Param('max_seconds', 20.0, 's, wall-time cap of one fine-tuning', 0.1, 600.0),
    Param('seed', 0, 'seed of the fine-tuning', 0, 2**31 - 1),
    Param('threads', 1, 'torch CPU threads', 1, 64),
]


class ModelAdapter(Node):
    """Serves `fine_tune` and keeps every model version it produced."""

    def __init__(self, **kwargs):
        super().__init__('model_adapter', **kwargs)
        self.p = declare_all(self, PARAMS)
        torch.set_num_threads(self.p['threads'])
        path = resolve(self.p['model_path'], DEFAULT_RNN)
        self.model = self.reference = None
        self.meta, self.versions = {}, []
        ratio = self.p['max_sensitivity_ratio']
        if 0.0 < ratio <= 1.0:
            raise ParameterError("parameter 'max_sensitivity_ratio': value %r is not allowed; "
                                 "allowed: 0 (off) or a factor in (1.0, 100.0]" % ratio)
        try:
            self.model, self.meta = load_model(path)
            self.reference = self.model
            self.versions = [(int(self.meta.get('version', 1)), path)]
        except ModelFileError as err:
            self.get_logger().error('no model to fine-tune, fine_tune will refuse: %s' % err)
        self.records = {}
        self.refused_records = 0
        self._pub = self.create_publisher(ModelInfo, 'model_update', qos.LATCHED)
        self.create_subscription(LayerRecord, 'layer_record', self._on_record, qos.RECORD)
        self.create_service(FineTune, 'fine_tune', self._on_fine_tune)

    def _on_record(self, msg: LayerRecord) -> None:
        """Keep a layer record, checked as it arrives: one that cannot be used (arrays of
        different lengths, more than MAX_RECORD_SAMPLES periods, values outside the data
        format's physical ranges) is refused here and never reaches a fine-tuning."""
        why = self._record_problem(msg)
        if why:
            self.refused_records += 1
            self.get_logger().warn('layer record of layer %d refused: %s'
                                   % (msg.stats.layer, why))
            return
        if msg.stats.layer == 0:
            self.records.clear()
        if msg.stats.layer not in self.records and len(self.records) >= MAX_RECORDS:
            del self.records[min(self.records)]
        self.records[msg.stats.layer] = msg

    @staticmethod
    def _record_problem(msg: LayerRecord) -> str:
        n = len(msg.s)
        if n > MAX_RECORD_SAMPLES:
            return '%d periods, more than %d' % (n, MAX_RECORD_SAMPLES)
        if len(msg.temperature) > MAX_RECORD_SAMPLES:
            return '%d temperature samples, more than %d' % (len(msg.temperature),
                                                               MAX_RECORD_SAMPLES)
        try:
            why = check_physical(record_to_sequence(msg))
        except (ValueError, TypeError, IndexError) as err:
            return str(err)
        return why or ''

    def _on_fine_tune(self, request, response):
        version = int(self.meta.get('version', 1))
        response.previous_version = response.version = version
        n = request.n_layers or self.p['n_layers']
        layers = sorted(k for k in self.records if k <= request.layer)[-n:]
        if self.model is None:
            response.accepted, response.message = False, 'no model loaded'
            return response
        if request.layer not in self.records:
            response.accepted = False
            response.message = 'no layer record for layer %d' % request.layer
            self.get_logger().warn(response.message)
            return response
        try:
            # the context of the records (previous layers' dh, ...) comes from all of them
            every = [record_to_sequence(self.records[k]) for k in sorted(self.records)]
            derive_context(every)
            seqs = [q for q in every if q.layer in layers]
            for q in seqs:
                why = check_physical(q)
                if why is not None:
                    raise ValueError('layer record refused: ' + why)
            lam = request.regularisation or self.p['regularisation']
            if not (math.isfinite(lam) and 0.0 <= lam <= 1e6):
                raise ValueError('regularisation %r is outside [0, 1e6]' % lam)
            res = finetune(self.model, seqs, lam=lam,
                           epochs=request.epochs or self.p['epochs'],
                           lr=self.p['learning_rate'], holdout_frac=self.p['holdout_fraction'],
                           seed=self.p['seed'], max_seconds=self.p['max_seconds'],
                           max_sensitivity_ratio=self.p['max_sensitivity_ratio'],
                           reference=self.reference, scope=self.p['scope'])
        except (ValueError, IndexError) as err:
            response.accepted, response.message = False, 'fine-tuning impossible: %s' % err
            self.get_logger().warn(response.message)
            return response
        response.holdout_error_old = float(res.err_old)
        response.holdout_error_new = float(res.err_new)
        response.duration = float(res.seconds)
        response.message = res.reason
        response.accepted = bool(res.accepted)
        if not res.accepted:
            self.get_logger().warn('fine-tuning on layer(s) %s rejected: %s' % (layers, res.reason))
            return response
        new_version = max(v for v, _ in self.versions) + 1
        meta = {'version': new_version, 'parent_version': version,
                'data_fingerprint': self.meta.get('data_fingerprint', ''),
                'created': datetime.datetime.now(datetime.timezone.utc).isoformat(),
                'finetuned_on_layers': layers, 'finetune_scope': self.p['scope'],
                'metrics': {'holdout_mse_old': res.err_old, 'holdout_mse_new': res.err_new}}
        os.makedirs(self.p['version_dir'], exist_ok=True)
        stem = os.path.join(self.p['version_dir'], 'model_v%04d' % new_version)
        pt = str(save_model(res.model_new, stem, meta))
        self.model, self.meta = load_model(pt)
        self.versions.append((new_version, pt))
        response.version = new_version
        if request.activate:
            info = model_info(self.meta, pt)
            info.header.stamp = self.get_clock().now().to_msg()
            info.header.frame_id = MODEL_FRAME
            self._pub.publish(info)
        self.get_logger().info('version %d from layer(s) %s: hold-out %.3g -> %.3g in %.2f s'
                               % (new_version, layers, res.err_old, res.err_new, res.seconds))
        return response


def main(args=None):
    raise SystemExit(run_node(ModelAdapter, args))


if __name__ == '__main__':
    main()
