"""The NIR tests share `peer_util` (peer runners and the teacher-forced reference): pytest runs
with --import-mode=importlib, so this folder is put on sys.path for it."""

import sys
from pathlib import Path

sys.path.append(str(Path(__file__).resolve().parent))
