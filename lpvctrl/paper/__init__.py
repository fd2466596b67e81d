"""The paper's published data (gains of Examples 1 and 2): data, not code. Depends on
:mod:`lpvctrl.model` only."""

from lpvctrl.paper.published import published_controller

__all__ = ["published_controller"]
