"""Experiment campaigns (strategies x conditions x seeds), their statistics (paper 000, Tables 4-9)
and their tables and plots. `hil campaign` is the command line."""

from hil.campaign.jobs import Campaign, load_campaign
from hil.campaign.runner import run_campaign

__all__ = ["Campaign", "load_campaign", "run_campaign"]
