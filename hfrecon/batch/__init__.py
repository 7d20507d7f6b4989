"""Campaigns: many logs processed (and evaluated) as Ray tasks, with one summary
(`hfrecon batch`). Ray is imported only when a campaign runs on it."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names __getattr__ serves, for type checkers
    from hfrecon.batch.campaign import Campaign, RunSpec, load_campaign
    from hfrecon.batch.runner import CampaignResult, run_campaign

__all__ = ["Campaign", "CampaignResult", "RunSpec", "load_campaign", "run_campaign"]


def __getattr__(name: str):
    if name in ("Campaign", "RunSpec", "load_campaign"):
        from hfrecon.batch import campaign

        return getattr(campaign, name)
    if name in ("CampaignResult", "run_campaign"):
        from hfrecon.batch import runner

        return getattr(runner, name)
    raise AttributeError(name)
