"""The layout's promises, checked on the source.

- No import cycle anywhere, imports under ``if TYPE_CHECKING:`` included.
- The top-level arrows: service -> sim, nxt_link only; sim/ and nxt_link/ import nothing of the project
  beyond themselves.
- service/ in floors (sub-packages), each importing only the floors below it that it names here:
  front ends (cli, http_api, foxglove_server) -> requests -> domain -> runs -> loop -> hardware, with
  telemetry a sink of runs and the domain, and records, errors and settings as leaves.
- Only the HTTP front end imports FastAPI, Starlette or uvicorn.
- No controller-kind switch outside the law classes and their registry (sim/*_law.py, sim/kinds/law_registry.py).
"""
import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("sim", "nxt_link", "service", "web")

# each floor of service/ and the floors it may import (besides itself; sim and nxt_link are open to all)
SERVICE_FLOORS: dict[str, set[str]] = {
    "cli": {"http_api", "foxglove_server", "domain", "hardware", "reproduction", "errors"},
    "http_api": {"requests", "domain", "hardware", "telemetry", "records", "errors", "settings"},
    "foxglove_server": {"requests", "domain", "runs", "records", "errors", "settings"},
    "requests": {"domain", "hardware", "records", "errors"},
    "domain": {"runs", "loop", "hardware", "telemetry", "records", "errors", "settings"},
    "runs": {"loop", "hardware", "telemetry", "records", "errors"},
    "loop": {"hardware", "records"},     # records: the loop's process finishes a file whose service died
    "hardware": set(),
    "telemetry": set(),
    "reproduction": set(),
    "records": set(),
    "errors": set(),
    "settings": set(),
    "": set(),                           # service/__init__.py: the version, which every floor may read
}
# each floor of sim/ and the floors it may import (besides itself and sim's root: errors, jit)
SIM_FLOORS: dict[str, set[str]] = {
    "physics": set(),                                        # the robot: parameters, equations, the NXT's chain
    "models": {"physics"},                                   # what a design is made on
    "control": {"physics", "models"},                        # the laws and their design
    "kernels": {"physics", "control"},                       # many robots or a whole run, compiled
    "studies": {"physics", "models", "control", "kernels"},  # what is asked of a design and a robot
    "kinds": {"physics", "models", "control", "kernels", "studies"},   # the controller kinds the service holds
    "": set(),                                               # sim/__init__, errors, jit
}
MAX_MODULES_PER_FOLDER = 12
WEB_FRAMEWORKS = {"fastapi", "starlette", "uvicorn"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py") if "node_modules" not in p.parts}


def _import_nodes(tree: ast.AST, type_checking: bool = True):
    """Every import statement; without ``type_checking``, not those under ``if TYPE_CHECKING:``."""
    if not type_checking:
        for node in ast.walk(tree):
            if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", None)) == \
                    "TYPE_CHECKING":
                node.body = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node


def _targets(name: str, path: Path, node: ast.AST, modules: dict[str, Path]) -> list[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        anchor = package.split(".")
        anchor = anchor[: len(anchor) - (node.level - 1)]
        base = ".".join(anchor + ([base] if base else []))
    # `from pkg import sub` imports the submodule pkg.sub when there is one
    return [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    out = set()
    for node in _import_nodes(ast.parse(path.read_text())):
        for target in _targets(name, path, node, modules):
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def external_imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Top-level names of what a module imports from outside the project."""
    out = set()
    for node in _import_nodes(ast.parse(path.read_text())):
        for target in _targets(name, path, node, modules):
            top = target.split(".")[0]
            if top and top not in PACKAGES:
                out.add(top)
    return out


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports_of(name, path, modules) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))
    for v in graph:
        if v not in index:
            visit(v)
    return found


def floor(module: str) -> str:
    """service.runs.session -> runs; service.settings -> settings; service -> ''."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def sim_floor(module: str) -> str:
    """sim.physics.dynamics -> physics; sim.control.balance.hybrid -> control; sim.errors, sim -> ''."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in SIM_FLOORS else ""


def test_the_graph_sees_the_project():
    graph = import_graph()
    assert {"sim.physics.dynamics", "service.domain.core", "nxt_link.brick", "service.hardware.nxt"} <= set(graph)
    assert "sim.physics.dynamics" in graph["sim.physics.plants"] and "nxt_link.brick" in graph["service.hardware.nxt"]
    assert "service.hardware.config" in graph["service.hardware.interface"]      # a TYPE_CHECKING import counts


def test_no_import_cycle_anywhere_type_checking_imports_included():
    assert cycles(import_graph()) == []


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_arrows_go_from_service_to_sim_and_nxt_link_only():
    allowed = {"sim": {"sim"}, "nxt_link": {"nxt_link"}, "web": {"web"},
               "service": {"service", "sim", "nxt_link", "web"}}
    wrong = [(src, dst) for src, dsts in import_graph().items() for dst in dsts
             if dst.split(".")[0] not in allowed[src.split(".")[0]]]
    assert wrong == []


def test_every_service_module_is_on_a_floor():
    loose = [m for m in project_modules() if m.startswith("service") and floor(m) not in SERVICE_FLOORS]
    assert loose == [], "each module of service/ belongs to a floor of SERVICE_FLOORS"


def test_the_floors_of_service_import_only_the_floors_below_them():
    wrong = []
    for src, dsts in import_graph().items():
        if not src.startswith("service"):
            continue
        for dst in dsts:
            if dst.startswith("service") and floor(dst) not in ("", floor(src), *SERVICE_FLOORS[floor(src)]):
                wrong.append((src, dst))
    assert wrong == []


def test_the_floor_rules_themselves_have_no_cycle():
    graph = {f: {d for d in dsts if d} for f, dsts in SERVICE_FLOORS.items() if f}
    assert cycles(graph) == []
    assert not SERVICE_FLOORS["records"] and not SERVICE_FLOORS["errors"] and not SERVICE_FLOORS["settings"]


def test_only_the_http_front_end_imports_fastapi_starlette_or_uvicorn():
    modules = project_modules()
    wrong = {name: sorted(external_imports_of(name, path, modules) & WEB_FRAMEWORKS)
             for name, path in modules.items() if not name.startswith("service.http_api")}
    assert {n: w for n, w in wrong.items() if w} == {}
    assert external_imports_of("service.http_api.app", modules["service.http_api.app"], modules) & WEB_FRAMEWORKS


def test_no_controller_kind_switch_outside_the_laws_and_their_registry():
    """Adding a kind is a class and a line in sim/kinds/law_registry.py: no isinstance on a law's type nor a
    comparison with a kind's name anywhere else in sim/ and service/."""
    switch = re.compile(r"isinstance\([^)]*(BalanceDesign|BalanceLaw|PidLaw|DiscreteGains)\)|kind\s*[!=]=\s*\"(pid|"
                        r"balance)\"")
    laws = {"sim/kinds/pid_law.py", "sim/kinds/balance_law.py", "sim/kinds/law_registry.py"}
    found = [f"{p.relative_to(ROOT)}:{i}" for pkg in ("sim", "service") for p in (ROOT / pkg).rglob("*.py")
             if str(p.relative_to(ROOT)) not in laws
             for i, line in enumerate(p.read_text().splitlines(), 1) if switch.search(line)]
    assert found == []


def test_every_sim_module_is_on_a_floor():
    loose = [m for m in project_modules() if m.startswith("sim.") and sim_floor(m) == ""
             and m not in ("sim.errors", "sim.jit")]
    assert loose == [], "each module of sim/ belongs to a floor of SIM_FLOORS (errors and jit are its root)"


def test_the_floors_of_sim_import_only_the_floors_below_them():
    wrong = [(src, dst) for src, dsts in import_graph().items() if src.startswith("sim")
             for dst in dsts if dst.startswith("sim") and sim_floor(dst) not in ("", sim_floor(src),
                                                                                  *SIM_FLOORS[sim_floor(src)])]
    assert wrong == []
    graph = {f: {d for d in dsts if d} for f, dsts in SIM_FLOORS.items() if f}
    assert cycles(graph) == []


def test_no_folder_of_the_numerics_holds_more_than_twelve_modules():
    folders: dict[Path, int] = {}
    for path in (ROOT / "sim").rglob("*.py"):
        if path.name != "__init__.py":
            folders[path.parent] = folders.get(path.parent, 0) + 1
    crowded = {str(f.relative_to(ROOT)): n for f, n in folders.items() if n > MAX_MODULES_PER_FOLDER}
    assert crowded == {}
    for package in {p.parent for p in (ROOT / "sim").rglob("*.py")}:
        init = package / "__init__.py"
        assert init.exists() and ast.get_docstring(ast.parse(init.read_text())), f"{package} says what lives there"


JS_IMPORT = re.compile(r'''^\s*import\s[^;]*?from\s+["']\./([\w-]+)\.js["']''', re.M | re.S)


def dashboard_graph() -> dict[str, set[str]]:
    """web/js: each module -> the modules it imports (static imports of "./x.js")."""
    folder = ROOT / "web" / "js"
    return {path.stem: set(JS_IMPORT.findall(path.read_text())) for path in folder.glob("*.js")}


def test_the_dashboard_graph_sees_its_modules():
    graph = dashboard_graph()
    assert {"main", "controls", "designer", "runs", "api"} <= set(graph)
    assert "controls" in graph["main"] and "api" in graph["designer"]


def test_the_dashboard_modules_import_no_circle():
    """A section that must tell another of a change says it through events.js, not by importing it back."""
    assert cycles(dashboard_graph()) == []
