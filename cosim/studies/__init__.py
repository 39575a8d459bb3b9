"""Studies built on the master: Monte-Carlo campaigns over a scenario's uncertainty, their durable
result store and reports, and robust gain tuning."""
