"""The layout holds: no import cycle, the CLI on the api and the checks it makes where they
live, the api a surface of the pipeline (the verbs, their results and settings), evaluation on
monitors' surface, recorders reached only through the pipeline, short modules.

Every module under smarla_logs/ and recorders/ is parsed (never imported) and each of its
imports becomes an edge, module-level and function-level alike, relative ones resolved:
`from .x import y` is an edge to x.y where that is a module, else to x; the api's names, taken
on first use (its _HOME), are edges to their homes. Left out, on purpose: imports under
`if TYPE_CHECKING:` (never run), other imports by name at run time (import_module: the
registry's and the lazy surfaces' way to stay out of cycles), and the implicit import of a
module's parent packages (a package's __init__ is an edge only where it is named).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("smarla_logs", "recorders")
# Issue 47: what smarla_logs/cli may import of the project besides its own modules. The verbs it
# calls through the api; what it checks or looks up before or around a verb it takes where that
# lives: a module of smarla_logs/pipeline/ (the preflights, the inputs, a verb's own checks
# beside it: any name there but a verb's), and the modules below, each for what it says (None:
# any of its names). Of smarla_logs.monitors only its surface: the settings' names its option
# types need (upper-case constants) and CLI_FROM_MONITORS; never a submodule of it.
CLI_MAY_IMPORT: dict[str, set[str] | None] = {
    "smarla_logs": {"__version__"},
    "smarla_logs.api": None,  # the verbs, their results and settings
    "smarla_logs.base.errors": None,  # the error hierarchy it turns into exit codes
    "smarla_logs.base.jsonout": None,  # the JSON it prints
    "smarla_logs.base.words": None,  # messages naming settings, written in its options' words
    # the output folders a run made and the locks it holds (main() cleans up after a failure)
    "smarla_logs.io.atomic": None,
    # an output folder's or file's refusals, before any log is read
    "smarla_logs.io.staged_outputs": {"check_output_folder", "check_file_output"},
    # an address without the Ray backend: the one refusal, said before the backend opens
    "smarla_logs.io.backends": {"ADDRESS_NEEDS_RAY"},
    "smarla_logs.evaluation.describe": {"monitor_text"},  # a monitor named as every report does
}
# The registry (--model's choices, and its help), what a monitor is as a record (inspect,
# --json), and the vocabulary's words and number formats (every surface says them alike).
CLI_FROM_MONITORS = {
    "model_names",
    "models",
    "describe",
    "describe_file",
    "name_of",
    "shown",
    "rate_text",
    "percent_text",
    "threshold_text",
    "signals_text",
    "timing_text",
    "in_words",
    "reads_text",
    "episode_alarm_text",
}


def module_files() -> dict[str, Path]:
    files = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            files[".".join(parts)] = path
    return files


MODULES = module_files()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST):
    """Every Import/ImportFrom node, skipping the bodies of `if TYPE_CHECKING:`."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                yield from _imports(child)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        yield from _imports(node)


def _project(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def imports_of(module: str) -> list[tuple[str, list[str]]]:
    """(imported module, the names taken from it) per import of `module`, project ones only."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in _imports(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, []) for alias in node.names if _project(alias.name)]
            continue
        if node.level:
            base = package.split(".")
            base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        if not _project(target):
            continue
        names = [alias.name for alias in node.names]
        submodules = [n for n in names if f"{target}.{n}" in MODULES]
        found += [(f"{target}.{n}", []) for n in submodules]
        rest = [n for n in names if n not in submodules]
        if rest or not submodules:
            found.append((target, rest))
    return found


def api_homes() -> dict[str, tuple[str, str]]:
    """Each name of smarla_logs.api -> (the module it lives in, its name there), from api.py's
    _HOME ("module" or "module:name", relative to smarla_logs)."""
    tree = ast.parse(MODULES["smarla_logs.api"].read_text())
    home = next(
        node.value
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "_HOME"
    )
    homes = {}
    for key, value in zip(home.keys, home.values, strict=True):
        module, _, name = value.value.partition(":")
        homes[key.value] = (f"smarla_logs.{module}", name or key.value)
    return homes


def import_graph() -> dict[str, set[str]]:
    graph = {
        module: {target for target, _ in imports_of(module) if target in MODULES}
        for module in MODULES
    }
    graph["smarla_logs.api"] |= {module for module, _ in api_homes().values()}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph as [a, b, ..., a], or None."""
    state: dict[str, str] = {}  # "open" on the DFS path, "done" after
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        path.append(node)
        for target in sorted(graph[node]):
            if state.get(target) == "open":
                return path[path.index(target) :] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        state[node] = "done"
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_checker_sees_module_and_function_level_imports_and_cycles() -> None:
    # The checker itself, on what it must see: a function-level relative import is an edge.
    edges = dict(imports_of("smarla_logs.cli.monitor_commands"))
    assert "smarla_logs.api" in edges  # imported inside the commands, `from .. import api`
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle() -> None:
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def cli_may_import(target: str, names: list[str]) -> bool:
    """Whether smarla_logs/cli may import `names` of `target` (a module of its own: yes)."""
    if target.startswith("smarla_logs.cli"):
        return True
    if target in CLI_MAY_IMPORT:
        allowed = CLI_MAY_IMPORT[target]
        return allowed is None or bool(names) and set(names) <= allowed
    if target.startswith("smarla_logs.pipeline."):  # a check or helper, never a verb
        return bool(names) and not set(names) & set(VERBS)
    if target == "smarla_logs.monitors":
        return bool(names) and all(n.isupper() or n in CLI_FROM_MONITORS for n in names)
    return False


def test_the_cli_calls_the_api_and_takes_its_checks_where_they_live() -> None:
    """smarla_logs/cli imports, of the project: the api (every verb it calls, through it); from
    smarla_logs/pipeline/ the preflights, the inputs and a verb's checks beside it (no verb);
    of monitors' surface the settings' names and the registry (CLI_FROM_MONITORS), never a
    submodule; and the few modules CLI_MAY_IMPORT names, for what it says."""
    wrong = [
        f"{module} imports {target} {names or ''}".rstrip()
        for module in MODULES
        if module.startswith("smarla_logs.cli")
        for target, names in imports_of(module)
        if not cli_may_import(target, names)
    ]
    assert not wrong, "\n".join(wrong)
    # The rule on what it must refuse and allow.
    assert not cli_may_import("smarla_logs.pipeline.fit", ["fit"])  # a verb: through the api
    assert not cli_may_import("smarla_logs.pipeline.inputs", [])  # a pipeline module whole
    assert not cli_may_import("smarla_logs.monitors.base", ["Monitor"])  # monitors' internals
    assert not cli_may_import("smarla_logs.monitors", ["load_monitor"])  # the api's
    assert not cli_may_import("smarla_logs.corpus", ["load_corpus"])
    assert not cli_may_import("smarla_logs.io.staged_outputs", ["output_folder"])
    assert cli_may_import("smarla_logs.pipeline.fit", ["check_level_search"])
    assert cli_may_import("smarla_logs.monitors", ["DEFAULT_SEED", "model_names"])


def test_outside_monitors_only_its_public_surface_is_imported() -> None:
    # evaluation/ above all (it measures the monitors it is given), and every other package.
    wrong = [
        f"{module} imports {target}"
        for module in MODULES
        if not module.startswith("smarla_logs.monitors")
        for target, _ in imports_of(module)
        if target.startswith("smarla_logs.monitors.")
    ]
    assert not wrong, "\n".join(wrong)


# Issue 33: long positional chains are where arguments get swapped; outside the CLI (whose
# commands typer calls by keyword) at most this many functions take more than four positional
# parameters, self and cls not counted. Today's 7: the plug-in protocols (classify,
# UnsafeWhen.__call__) and three constructors.
MOST_LONG_POSITIONAL = 10


def long_positional_functions() -> list[str]:
    found = []
    for module, path in MODULES.items():
        if module.startswith("smarla_logs.cli"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                names = [a.arg for a in node.args.posonlyargs + node.args.args]
                if names[:1] in (["self"], ["cls"]):
                    names = names[1:]
                if len(names) > 4:
                    found.append(f"{module}.{node.name} ({len(names)})")
    return found


def test_few_functions_take_long_positional_chains() -> None:
    found = long_positional_functions()
    assert found, "the count sees nothing: the walk is broken"
    assert len(found) <= MOST_LONG_POSITIONAL, "\n".join(found)


# Issue 40: a model is one package and a registry entry, so nothing outside its package names it.
def model_packages() -> dict[str, str]:
    """Registered model -> its package: the package of its pyproject.toml entry point's module
    (smarla_logs.monitors.smarla:SafetyMonitor -> smarla_logs.monitors.smarla)."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return {
        name: value.partition(":")[0]
        for name, value in project["entry-points"]["smarla.monitors"].items()
    }


def model_words() -> dict[str, str]:
    """Each name a shipped model goes by -> its package: its registered name and the names its
    files carry (its class's file_models: the boosted model's "step")."""
    from smarla_logs.monitors import registered

    words = {}
    for name, package in model_packages().items():
        for word in (name, *registered(name).file_models):
            words[word] = package
    return words


def _model_literals(tree: ast.AST, words) -> list[tuple[int, str]]:
    """(line, word) of each string literal equal to a model's name that is compared with
    (==, !=, in, not in; alone or in a tuple, list or set), a dict literal's key, a match
    pattern or the value of a `model=` keyword: the ways a caller branches on a model."""

    def named(node) -> list[str]:
        if isinstance(node, ast.Constant) and node.value in words:
            return [node.value]
        if isinstance(node, ast.Tuple | ast.List | ast.Set):
            return [word for element in node.elts for word in named(element)]
        return []

    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for operand in (node.left, *node.comparators):
                found += [(node.lineno, word) for word in named(operand)]
        elif isinstance(node, ast.Dict):
            found += [(node.lineno, w) for key in node.keys if key for w in named(key)]
        elif isinstance(node, ast.MatchValue):
            found += [(node.lineno, word) for word in named(node.value)]
        elif isinstance(node, ast.keyword) and node.arg == "model":
            found += [(node.value.lineno, word) for word in named(node.value)]
    return found


def _surface_homes() -> dict[str, str]:
    """Each name of smarla_logs.monitors' public surface -> the module it lives in."""
    tree = ast.parse((ROOT / "smarla_logs" / "monitors" / "__init__.py").read_text())
    home = next(
        node.value
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "_HOME"
    )
    return {
        key.value: f"smarla_logs.monitors.{value.value}"
        for key, value in zip(home.keys, home.values, strict=True)
    }


# SMARLA's abstract-state features and training rows stay named options of the API and the CLI
# (FitSettings' features, trees and train_on; --features, --trees, --train-on): these two
# modules take their vocabulary (and default) from SMARLA's package, nothing else of it.
SMARLA_VOCABULARY = {
    "smarla_logs.cli.options": {"smarla_logs.monitors": {"KINDS", "TRAIN_ON"}},
}


def test_no_model_is_named_outside_its_package() -> None:
    """Outside a shipped model's package (the package of its `smarla.monitors` entry point,
    with its subpackages), no module of smarla_logs/ or recorders/:
    - branches on a model's name: a string literal equal to one of the names the model goes by
      (its registered name, and the info.model names of its files) compared with (==, !=, in,
      not in, alone or inside a tuple, list or set literal), used as a dict literal's key or a
      match pattern, or passed as `model=`;
    - imports a module of a model's package, or a name that smarla_logs.monitors' surface takes
      from one (SafetyMonitor, SmarlaParams, BoostedMonitor, HybridParams...).
    Naming a model as data stays allowed where no branch follows: the defaults
    (settings.DEFAULT_MODEL, PAPER_MODEL), the model of files older than info.model
    (base.FILES_WITHOUT_MODEL), the entry points, messages and help texts. Callers ask the
    Monitor interface instead (its criteria, bounds, label, settings, comparison candidates)."""
    words = model_words()
    packages = set(model_packages().values())
    homes = _surface_homes()

    def inside(module: str, package: str) -> bool:
        return module == package or module.startswith(package + ".")

    wrong = []
    for module, path in MODULES.items():
        own = {p for p in packages if inside(module, p)}
        for line, word in _model_literals(ast.parse(path.read_text()), words):
            if words[word] not in own:
                wrong.append(f"{module}:{line} branches on the model name {word!r}")
        for target, names in imports_of(module):
            allowed = SMARLA_VOCABULARY.get(module, {}).get(target, set())
            names = [n for n in names if n not in allowed]
            if allowed and not names:
                continue
            for package in packages - own:
                if inside(target, package):
                    wrong.append(f"{module} imports {target}")
                taken = [n for n in names if inside(homes.get(n, ""), package)]
                if target == "smarla_logs.monitors" and taken:
                    wrong.append(f"{module} imports {taken} of {package}")
    assert not wrong, "\n".join(wrong)


def test_the_model_name_check_sees_each_way_of_branching(tmp_path) -> None:
    words = {"smarla": "smarla_logs.monitors.smarla"}
    source = (
        'a = x == "smarla"\n'
        'b = model in ("hybrid", "smarla")\n'
        'c = {"smarla": 1}\n'
        'f(model="smarla")\n'
        'match m:\n    case "smarla":\n        pass\n'
        'print("smarla")\n'  # data, not a branch
        'DEFAULT = "smarla"\n'
    )
    found = _model_literals(ast.parse(source), words)
    assert [line for line, _ in found] == [1, 2, 3, 4, 6]


# Issue 40: one job a module. A module over this many lines holds more than one; the ones
# listed are being taken apart (each entry says by what) and fail here once they are not.
MOST_LINES = 600
OVER_MOST_LINES: dict[str, str] = {}


def test_no_module_of_smarla_logs_is_over_600_lines() -> None:
    lines = {
        module: len(path.read_text().splitlines())
        for module, path in MODULES.items()
        if module.startswith("smarla_logs")
    }
    over = sorted(m for m, n in lines.items() if n > MOST_LINES and m not in OVER_MOST_LINES)
    assert not over, "\n".join(f"{m}: {lines[m]} lines" for m in over)
    stale = [m for m in OVER_MOST_LINES if lines.get(m, 0) <= MOST_LINES]
    assert not stale, f"no longer over {MOST_LINES} lines (or gone), drop from the list: {stale}"


def test_smarla_logs_reaches_recorders_only_through_the_pipeline() -> None:
    # viz above all: a format 1.0 log's scene is drawn by the case plug-in found by its entry
    # point, never by importing recorders.
    wrong = [
        f"{module} imports {target}"
        for module in MODULES
        if module.startswith("smarla_logs") and not module.startswith("smarla_logs.pipeline")
        for target, _ in imports_of(module)
        if target.split(".")[0] == "recorders"
    ]
    assert not wrong, "\n".join(wrong)


# Issue 47: the api is the verbs, their results and settings (and the inputs several verbs take,
# loaded once), at most MOST_API_NAMES names; whatever else a caller of the pipeline needs (the
# CLI's checks before a verb) it takes where it lives.
MOST_API_NAMES = 30
VERBS = ("fit", "select_level", "replay", "evaluate", "compare", "compare_page", "analyse",
         "calibrate", "check", "viz", "reproduce", "record", "train_agent", "annotate",
         "import_minari", "export_minari")  # fmt: skip
RESULTS = ("FitResult", "ReplayResult", "EvaluationResult", "Analysis", "CaseAnalysis",
           "VizResult", "TrainedAgent")  # fmt: skip
SETTINGS = ("FitSettings", "open_backend", "strict_reading")  # a fit's; the backend the
# verbs' tasks run on; whether a damaged log stops them (--strict)
INPUTS = ("load_logs", "load_monitor")  # a corpus or a monitor loaded once for several verbs
API_SURFACE = VERBS + RESULTS + SETTINGS + INPUTS


def test_the_api_defines_nothing_it_takes_every_verb_from_the_pipeline() -> None:
    """api.py defines nothing but its lazy surface (PEP 562: __dir__, and the __getattr__ that
    smarla_logs.base.lazy's surface makes of its _HOME), imports nothing of the project but that
    surface (which imports nothing of it), and names each verb and result's home in
    smarla_logs/pipeline/ (its _HOME, parsed), a home that exists."""
    tree = ast.parse(MODULES["smarla_logs.api"].read_text())
    defined = [
        node.name
        for node in tree.body
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
    ]
    assert defined == ["__dir__"], f"defined in api.py: {defined}"
    hooks = [
        node.value
        for node in tree.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "__getattr__"
    ]
    assert len(hooks) == 1 and isinstance(hooks[0], ast.Call), "api.py's __getattr__"
    assert getattr(hooks[0].func, "id", "") == "_surface", "a __getattr__ not the lazy surface's"
    assert getattr(hooks[0].args[1], "id", "") == "_HOME", "a surface of other names than _HOME"
    surface = [("smarla_logs.base.lazy", ["surface"])]
    assert imports_of("smarla_logs.api") == surface, "an import of the project in api.py"
    assert imports_of("smarla_logs.base.lazy") == [], "an import of the project in the surface"
    homes = api_homes()
    missing = sorted(module for module, _ in homes.values() if module not in MODULES)
    assert not missing, f"homes that are no module: {missing}"
    wrong = sorted(
        name
        for name in VERBS + RESULTS
        if not homes.get(name, ("",))[0].startswith("smarla_logs.pipeline.")
    )
    assert not wrong, f"verbs and results not from smarla_logs/pipeline/: {wrong}"


def test_the_api_is_the_verbs_their_results_and_settings() -> None:
    """At most MOST_API_NAMES public names, each a verb, a result, a setting or an input, each
    what its home holds under that name (imported here: the one layout test that imports)."""
    import types

    from smarla_logs import api

    public = sorted(
        name
        for name in dir(api)
        if not name.startswith("_")
        and name != "annotations"
        and not isinstance(getattr(api, name), types.ModuleType)
    )
    assert len(public) <= MOST_API_NAMES, f"{len(public)} names: {public}"
    assert public == sorted(API_SURFACE), f"not a verb, result or setting: {public}"
    assert sorted(api.__all__) == public
    for name, (module, there) in api_homes().items():
        home = __import__(module, fromlist=[there])
        assert getattr(api, name) is getattr(home, there), name


# Issue 47: the top level shows the architecture. A room is a first-level package or module of
# a package; rooms import each other one way only, every import counted: module- and
# function-level, under TYPE_CHECKING too, and import_module strings (absolute or relative).
MOST_LOOSE_MODULES = 4  # at the top of smarla_logs/, besides __init__, __main__ and api


def room_edges(package: str) -> dict[str, set[str]]:
    """Room -> the rooms it imports, for the rooms one level below `package`."""
    depth = package.count(".") + 1
    edges: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        if not module.startswith(package + ".") or module.count(".") < depth:
            continue
        room = module.split(".")[depth]
        is_package = path.name == "__init__.py"
        here = module if is_package else module.rpartition(".")[0]
        targets = []
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = here.split(".")[: len(here.split(".")) - max(node.level - 1, 0)]
                target = ".".join(base + [node.module or ""]) if node.level else node.module
                targets += [target or ""] + [f"{target}.{a.name}" for a in node.names]
            elif (
                isinstance(node, ast.Call)
                and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
                and node.args
                and isinstance(node.args[0], ast.Constant)
            ):
                name = node.args[0].value
                if name.startswith("."):  # relative to the module's own package
                    dots = len(name) - len(name.lstrip("."))
                    parts = here.split(".")
                    name = ".".join(parts[: len(parts) - dots + 1] + [name.lstrip(".")])
                targets.append(name)
        for target in targets:
            parts = target.split(".")
            if target.startswith(package + ".") and len(parts) > depth:
                other = parts[depth]
                if other != room and f"{package}.{other}" in MODULES:
                    edges.setdefault(room, set()).add(other)
        edges.setdefault(room, set())
    if package == "smarla_logs":  # the api's names, each imported from its home on first use
        edges["api"] |= {module.split(".")[1] for module, _ in api_homes().values()}
    return edges


def test_the_room_check_sees_function_level_imports_and_import_module_strings() -> None:
    edges = room_edges("smarla_logs")
    assert "base" in edges["io"]  # io/atomic.py: the error hierarchy
    assert {"cli", "pipeline", "monitors", "logformat"} <= set(edges)


def test_the_top_level_is_a_few_rooms_none_in_a_circle() -> None:
    loose = sorted(
        module
        for module, path in MODULES.items()
        if module.count(".") == 1
        and module.startswith("smarla_logs.")
        and path.name != "__init__.py"
        and module.split(".")[1] not in ("__main__", "api")
    )
    assert len(loose) <= MOST_LOOSE_MODULES, f"loose modules at the top: {loose}"
    cycle = find_cycle(room_edges("smarla_logs"))
    assert cycle is None, "rooms in a circle: " + " -> ".join(cycle or [])


def test_no_two_rooms_of_monitors_import_each_other() -> None:
    """Issue 47: inside smarla_logs/monitors the first-level modules and subpackages (the
    interface, the registry, the settings, rule/, each model's package...) import each other
    one way only, every import counted as for the top level (function-level ones and
    import_module strings, relative ones resolved): no name imported by a string to dodge a
    cycle, no room that needs another which needs it back."""
    edges = room_edges("smarla_logs.monitors")
    assert {"interface", "registry", "settings", "rule", "smarla", "boosted"} <= set(edges)
    assert "interface" in edges["smarla"] and "interface" not in edges["rule"]
    cycle = find_cycle(edges)
    assert cycle is None, "rooms of monitors in a circle: " + " -> ".join(cycle or [])


def test_the_room_check_of_monitors_sees_import_module_strings(tmp_path) -> None:
    # The registry once reached the interface and the settings by import_module(".base") and
    # import_module(".settings"): strings the room check counts, relative ones resolved.
    module = "smarla_logs.monitors.registry"
    source = MODULES[module].read_text()
    assert "import_module" not in source  # by a statement now, one way: registry -> settings
    edges = room_edges("smarla_logs.monitors")
    assert edges["registry"] == {"settings"}
