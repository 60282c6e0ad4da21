"""What every room may import, and which imports nothing of the project: the error hierarchy
(errors.py), messages that name settings in the words of the surface showing them
(words.py), names from users and files as data (names.py: file names, links, escaped text),
every JSON a file carries bounded (bounded_json.py), the JSON a command prints (jsonout.py),
the no-op callback (callbacks.py), matplotlib's pyplot, headless (headless.py), the surface
whose names import on first use (lazy.py: the api's, monitors' and its models'), and the case
plug-ins found by the name a log carries, among the registered ones only (case_plugins.py)."""
