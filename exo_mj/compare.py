"""Former home of ``exo-mj paper``; the code is now the package :mod:`exo_mj.paper`.

Kept only so that ``exo_mj/cli.py``'s ``from exo_mj import compare`` keeps working; once cli.py imports
``from exo_mj import paper as compare`` (or uses :mod:`exo_mj.paper` directly) this module can go.
"""

from exo_mj.paper import headline, paper_report  # noqa: F401
