"""The members every plain selection rule of the tests shares: one scoring per node (no
refill cursor), neither stochastic nor revising. A test's rule inherits them and adds
``size`` and ``select`` (docs/architecture.md, "Adding a selection rule")."""

from __future__ import annotations

from pajax.search.selection import DONE


class OneShotRule:
    """A plain rule's members besides ``size`` and ``select``."""

    cursor_dtypes = ()
    stochastic = False
    revising = False

    def check(self, lambdas):
        pass

    def cursor_values(self, cursor):
        return ()

    def cursor_after(self, actions, k, scores):
        return DONE
