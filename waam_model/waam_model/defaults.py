"""Where the shipped model files are: share/waam_model/models on an install."""
import os

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

DEFAULT_RNN = 'rnn16.pt'
DEFAULT_LOGLOG = 'loglog.json'


def models_dir() -> str:
    try:
        return os.path.join(get_package_share_directory('waam_model'), 'models')
    except PackageNotFoundError:
        return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                            'models')


def resolve(path: str, default_name: str) -> str:
    """'' -> the shipped file; a relative name -> inside the shipped models folder if there."""
    if not path:
        return os.path.join(models_dir(), default_name)
    if not os.path.isabs(path) and not os.path.exists(path):
        candidate = os.path.join(models_dir(), path)
        if os.path.exists(candidate):
            return candidate
    return path
