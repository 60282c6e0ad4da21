"""Where bytes go and where work runs: URLs and their file systems (storage.py), writes that are
whole or absent (atomic.py), a verb's outputs staged beside and moved in whole
(staged_outputs.py; the moves themselves, and a killed move put right by the next run, in
staged_moves.py) and what an output may replace (output_refusals.py: only the tool's own
earlier output), the one writer of a verb's files under a folder or a URL (output_files.py),
and the backends tasks run on (backends.py: this process, local processes, Ray; children that
die with their parent)."""
