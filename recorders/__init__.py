"""The recording side of smarla-logs (needs the [record] extra): agents, case studies, recorder."""
