"""Contact-force analysis: EN 50318 statistics, PSD, SPWVD and defect localisation."""
from .stats import (CUTOFF_HZ, STAT_KEYS, STATS_RATE_HZ, Filtered, central_section, contact_stats,
                    filtered_at_stats_rate, lowpass)

__all__ = ["CUTOFF_HZ", "STAT_KEYS", "STATS_RATE_HZ", "Filtered", "central_section", "contact_stats", "filtered_at_stats_rate",
           "lowpass"]
