"""The flight log, as PX4's logger: a ULog file per flight (``logger``), its format
(``ulog_writer``), what it holds and how often (``logged_topics``), and how the topics are
sampled at the navigation tick (``flight_samples``) and built in blocks (``topic_builders``).
"""
