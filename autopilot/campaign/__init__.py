"""Campaigns: many headless flights over sampled parameters, flown on Ray.

``spec`` reads and checks a campaign's TOML, ``sampling`` gives each run its inputs from
the campaign's seed and its index, ``cases`` flies a batch of runs, ``engine`` spreads the
batches over a Ray cluster (a local one by default) and keeps each finished one,
``results`` joins them into one table with its summary and plots, ``cli`` is
``pida-campaign``.
"""
