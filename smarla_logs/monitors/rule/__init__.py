"""The alarm rule and its decisions, whatever the model: the rule and its calibration
(calibration.py), the first alarms and the confusion counts a replay, an evaluation, the
comparison and the online step share (decisions.py), the promise measured (promise.py), a new
rule on new logs (recalibration.py), whether a monitor still holds on them (drift.py) and the
warnings a rule's calibration deserves (checks.py). Other packages import these names from
smarla_logs.monitors."""
