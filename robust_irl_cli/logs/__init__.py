"""Sensor logs (MCAP): simulation, reading with salvage, inspection, and ingest into epochs.

Modules: ``settings`` (config sections), ``ros2`` (message definitions, CDR), ``mcap_read``
(robust reading), ``simulate``, ``info``, ``ingest`` (``ingest_logs``, ``load_ingest``).
Kept import-light: ``config.py`` imports ``settings`` from here.
"""
