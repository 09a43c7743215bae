"""Loading YAML trees: parameters, ports, references, subtrees, and clear errors for bad input."""

import re
import textwrap

import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import PACKAGE_DIR, load_tree


def load_text(tmp_path, text, overrides=None, name="tree.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return load_tree(path, overrides)


def problems(tmp_path, text, overrides=None):
    with pytest.raises(LoadError) as info:
        load_text(tmp_path, text, overrides)
    return [str(p) for p in info.value.problems]


def test_parameter_keeps_its_type_when_alone_and_is_text_inside_a_string(tmp_path):
    h = Harness(
        tree_text(
            """
        Sequence:
          children:
            - SetBlackboard: {output_key: n, value: "${n}"}
            - SetBlackboard: {output_key: label, value: "n=${n} cost $$5"}
        """,
            "params: {n: 3}\n",
        ),
        tmp_path,
    )
    h.tick()
    assert h.blackboard["n"] == 3
    assert h.blackboard["label"] == "n=3 cost $5"


def test_set_override_is_parsed_as_a_yaml_scalar_and_wins(tmp_path):
    spec = load_text(
        tmp_path, tree_text("Retry: {num_attempts: '${n}', child: AlwaysSuccess}", "params: {n: 3}\n"), {"n": 7}
    )
    assert spec.root.ports["num_attempts"].literal == 7
    assert spec.params == {"n": 7}


def test_unknown_parameters_are_errors(tmp_path):
    found = problems(tmp_path, tree_text("Log: {message: '${mesage}'}", "params: {message: hi}\n"), {"other": 1})
    assert any("unknown parameter 'mesage' (expected message)" in p for p in found)
    assert any("--set other: unknown parameter 'other'" in p for p in found)


def test_dotted_references_read_fields_of_mappings(tmp_path):
    h = Harness(
        tree_text("""
        Sequence:
          children:
            - SetBlackboard: {output_key: pose, value: {x: 0.25, frame: {name: world}}}
            - SetBlackboard: {output_key: x, value: "{pose.x}"}
            - SetBlackboard: {output_key: frame, value: "{pose.frame.name}"}
        """),
        tmp_path,
    )
    assert h.tick() == Status.SUCCESS
    assert (h.blackboard["x"], h.blackboard["frame"]) == (0.25, "world")


def test_double_braces_are_literal_and_a_lone_brace_is_an_error(tmp_path):
    h = Harness(tree_text("SetBlackboard: {output_key: s, value: 'a {{b}} c'}"), tmp_path)
    h.tick()
    assert h.blackboard["s"] == "a {b} c"
    assert any("a lone '{'" in p for p in problems(tmp_path, tree_text("Log: {message: 'a {b c'}")))


def test_error_names_file_line_column_node_path_and_the_expected_option(tmp_path):
    text = (
        "tree: t\nroot:\n  Sequence:\n    name: draw-all\n    children:\n"
        "      - Retry:\n          attempts: 3\n          child: AlwaysSuccess\n"
    )
    found = problems(tmp_path, text)
    assert f"{tmp_path / 'tree.yaml'}:7:11: draw-all/Retry: unknown option 'attempts' (expected num_attempts)" in found
    assert any(
        p.startswith(f"{tmp_path / 'tree.yaml'}:6:9: draw-all/Retry: missing required port 'num_attempts'")
        for p in found
    )


def test_every_problem_is_reported_not_only_the_first(tmp_path):
    found = problems(
        tmp_path,
        tree_text("""
        Sequence:
          children:
            - Sequnce: {children: [AlwaysSuccess]}
            - Retry: {num_attempts: three, child: AlwaysSuccess}
            - Wait: {}
            - Log: {message: hi, colour: red}
        """),
    )
    assert len(found) == 4
    assert "unknown node type 'Sequnce' (expected Sequence)" in found[0]
    assert "port 'num_attempts': expected int, got str 'three'" in found[1]
    assert "missing required port 'seconds' (float: how long to wait, s)" in found[2]
    assert "unknown option 'colour'" in found[3]


@pytest.mark.parametrize(
    "text,expected",
    [
        ("", "empty file"),
        ("tree: t\nroot: [\n", "YAML syntax"),
        ("- a\n- b\n", "a tree file is a mapping"),
        ("tree: t\n", "'root' (the tree's top node) is required"),
        ("tree: t\nroot: AlwaysSuccess\nroots: 1\n", "unknown top-level key 'roots' (expected root)"),
        (
            "tree: t\nroot:\n  Sequence: {children: [AlwaysSuccess]}\n  Fallback: {children: [AlwaysSuccess]}\n",
            "one-key mapping",
        ),
        ("tree: t\nroot: [AlwaysSuccess]\n", "one-key mapping"),
        ("tree: t\nroot: {Sequence: [AlwaysSuccess]}\n", "options must be a mapping"),
        ("tree: t\nroot: {Log: {message: a, message: b}}\n", "duplicate key 'message'"),
        ("tree: t\nroot: {Sequence: {children: AlwaysSuccess}}\n", "'children' must be a list"),
        ("tree: t\nroot: {Sequence: {}}\n", "needs at least 1 child"),
        ("tree: t\nroot: {AlwaysSuccess: {child: AlwaysSuccess}}\n", "it is a leaf and takes none"),
        ("tree: t\nroot: {Sequence: {child: AlwaysSuccess}}\n", "it takes 'children'"),
        ("tree: t\nroot: {SetBlackboard: {output_key: 'a b', value: 1}}\n", "not a valid name"),
        ("tree: t\nroot: {Increment: {key: x, by: true}}\n", "expected float, got bool"),
        ("tree: t\nroot: {Compare: {key: x, op: '=~', value: 1}}\n", "op '=~' is not one of"),
        ("tree: t\nroot: {Wait: {seconds: -1}}\n", "seconds must not be negative"),
        ("tree: t\nroot: {Timeout: {seconds: 0, child: AlwaysSuccess}}\n", "seconds must be positive"),
        ("tree: t\nroot: {FileSize: {path: nowhere.txt}}\n", "file not found: nowhere.txt"),
        ("tree: t\nroot: {FileSize: {path: x.txt, size: 3}}\n", "is an output and needs a {key}"),
        ("tree: t\nroot: &a {Sequence: {children: [*a]}}\n", "recursive YAML alias"),
        ("tree: t\nroot: {Log: {message: !!int abc}}\n", "bad scalar"),
        ("tree: t\nroot: {Log: {name: a/b, message: x}}\n", "without '/'"),
        ('tree: t\nroot: {SubTree: {file: "a\\0b.yaml"}}\n', "not a usable subtree file name"),
        ('tree: t\nroot: {FileSize: {path: "a\\0b"}}\n', "not a usable path"),
        ("tree: t\nparams: {p: [1, 2]}\nroot: {Log: {message: 'p=${p}'}}\n", "parameter 'p' is a list or mapping"),
        ("tree: t\nroot: {Log: {message: '${nope}'}}\n", "unknown parameter 'nope'"),
        ("tree: t\nroot: {SubTree: {id: t}}\n", "subtree 't' includes itself (t -> t)"),
    ],
)
def test_bad_input_is_a_clear_load_error(tmp_path, text, expected):
    found = problems(tmp_path, text)
    assert any(expected in p for p in found), found
    assert all(p.startswith(str(tmp_path / "tree.yaml")) for p in found)


def test_subtree_files_and_paths_resolve_against_their_own_folder(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "data.txt").write_text("12345")
    (tmp_path / "sub" / "inner.yaml").write_text(
        tree_text("FileSize: {path: data.txt, size: '{size}'}").replace("tree: t", "tree: inner")
    )
    (tmp_path / "sub" / "outer.yaml").write_text(
        tree_text("SubTree: {file: inner.yaml, size: '{size}'}").replace("tree: t", "tree: outer")
    )
    h = Harness(
        tree_text(
            """
        Sequence:
          children:
            - SubTree: {id: measure, size: "{bytes}"}
        """,
            "subtrees:\n  measure: {file: sub/outer.yaml}\n",
        ),
        tmp_path,
    )
    assert h.tick() == Status.SUCCESS
    assert h.blackboard["bytes"] == 5
    assert list(h.nodes)[0] == "Sequence/measure/inner/FileSize"


def test_relative_paths_fall_back_to_the_package_and_set_paths_to_the_working_folder(tmp_path, monkeypatch):
    spec = load_text(tmp_path, tree_text("FileSize: {path: cli.py}"))
    assert spec.root.ports["path"].literal == PACKAGE_DIR / "cli.py"
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "f.txt").write_text("x")
    monkeypatch.chdir(tmp_path / "here")
    spec = load_text(tmp_path, tree_text("FileSize: {path: '${p}'}", "params: {p: missing.txt}\n"), {"p": "f.txt"})
    assert spec.root.ports["path"].literal == tmp_path / "here" / "f.txt"


def test_a_subtree_that_includes_itself_is_an_error(tmp_path):
    found = problems(
        tmp_path,
        tree_text(
            "SubTree: {id: a}",
            """
        subtrees:
          a: {root: {Sequence: {children: [{SubTree: {id: b}}]}}}
          b: {root: {SubTree: {id: a}}}
        """,
        ),
    )
    assert any("subtree 'a' includes itself (t -> a -> b -> a)" in p for p in found), found


def test_a_file_that_includes_itself_is_an_error(tmp_path):
    (tmp_path / "loop.yaml").write_text("tree: loop\nroot: {SubTree: {file: loop.yaml}}\n")
    with pytest.raises(LoadError, match="subtree 'loop' includes itself"):
        load_tree(tmp_path / "loop.yaml")


def test_unknown_subtree_id_and_missing_file(tmp_path):
    found = problems(
        tmp_path,
        tree_text(
            """
        Sequence:
          children:
            - SubTree: {id: pik}
            - SubTree: {file: nope.yaml}
        """,
            "subtrees:\n  pick: {root: AlwaysSuccess}\n",
        ),
    )
    assert any("unknown subtree id 'pik' (expected pick)" in p for p in found)
    assert any("subtree file not found: nope.yaml" in p for p in found)


def test_sibling_names_are_made_unique_in_paths(tmp_path):
    spec = load_text(tmp_path, tree_text("Sequence: {children: [AlwaysSuccess, AlwaysSuccess, AlwaysSuccess]}"))
    assert [c.path for c in spec.root.children] == [
        "Sequence/AlwaysSuccess",
        "Sequence/AlwaysSuccess#2",
        "Sequence/AlwaysSuccess#3",
    ]


def test_a_wrong_type_on_the_blackboard_is_caught_when_read(tmp_path):
    h = Harness(
        tree_text("""
        Sequence:
          children:
            - SetBlackboard: {output_key: n, value: text}
            - Increment: {key: n}
        """),
        tmp_path,
    )
    with pytest.raises(Exception, match="port 'key' expects float, entry 'n' holds str"):
        h.tick()


def test_a_link_between_ports_of_two_types_is_refused_when_the_tree_loads(tmp_path, capsys):
    from shokunin.cli import main

    tree = """
    tree: t
    root:
      Sequence:
        children:
          - StartBend: {springback: "{springback}", drag: "{drag}"}
          - SecondPressDue: {unmodelled: true, springback: "{%s}"}
    """
    (tmp_path / "t.yaml").write_text(textwrap.dedent(tree % "drag"))
    assert main(["validate", str(tmp_path / "t.yaml")]) == 2
    out = capsys.readouterr()
    assert (
        "Sequence/SecondPressDue: port 'springback' expects SpringbackModel, but entry 'drag' is written by "
        "Sequence/StartBend's port 'drag' as DragModel" in out.out + out.err
    )
    (tmp_path / "t.yaml").write_text(textwrap.dedent(tree % "springback"))
    assert main(["validate", str(tmp_path / "t.yaml")]) == 0


def test_an_unknown_parameter_is_reported_once(tmp_path):
    assert len(problems(tmp_path, tree_text("Log: {message: '${nope}'}"))) == 1


def test_a_billion_laughs_file_is_refused_quickly(tmp_path):
    lines = ["tree: t", "a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    lines.append("root: {SetBlackboard: {output_key: v, value: *a8}}")
    found = problems(tmp_path, "\n".join(lines) + "\n")
    assert any("aliases expand the document to more than" in p for p in found)


def test_yaml_merge_keys_may_be_overridden(tmp_path):
    h = Harness(
        tree_text("""
        Sequence:
          children:
            - SetBlackboard: &w {output_key: a, value: 1}
            - SetBlackboard: {<<: *w, output_key: b}
        """),
        tmp_path,
    )
    h.tick()
    assert (h.blackboard["a"], h.blackboard["b"]) == (1, 1)


def test_list_parameters_and_overrides_keep_their_type(tmp_path):
    h = Harness(
        tree_text("SetBlackboard: {output_key: p, value: '${p}'}", "params: {p: [0, 1]}\n"), tmp_path, {"p": [2, 3]}
    )
    h.tick()
    assert h.blackboard["p"] == [2, 3]


def test_a_parameters_default_may_name_another_and_follows_its_override(tmp_path):
    text = tree_text("Log: {message: '${scene}'}", "params: {mode: nbc, scene: 'plate_${mode}'}\n")
    assert load_text(tmp_path, text).params["scene"] == "plate_nbc"
    spec = load_text(tmp_path, text, {"mode": "nbv"})
    assert spec.params["scene"] == "plate_nbv" and spec.root.ports["message"].literal == "plate_nbv"
    assert load_text(tmp_path, text, {"mode": "nbv", "scene": "mine"}).params["scene"] == "mine"  # set: as it is


def test_parameter_defaults_resolve_in_chains_and_a_cycle_is_an_error(tmp_path):
    chain = tree_text("Log: {message: hi}", "params: {a: 'x${b}', b: '${c}', c: 1, d: '$${c}'}\n")
    assert {k: v for k, v in load_text(tmp_path, chain).params.items()} == {"a": "x1", "b": 1, "c": 1, "d": "${c}"}
    (itself,) = problems(tmp_path, tree_text("Log: {message: hi}", "params: {a: 'x${a}'}\n"))
    assert "params.a" in itself and "cycle: a -> a" in itself
    (cycle,) = problems(tmp_path, tree_text("Log: {message: hi}", "params: {a: '${b}', b: 'y${a}'}\n"))
    assert "cycle: a -> b -> a" in cycle
    (unknown,) = problems(tmp_path, tree_text("Log: {message: hi}", "params: {a: '${nope}'}\n"))
    assert "params.a" in unknown and "unknown parameter 'nope'" in unknown


def test_parameters_of_an_included_file_are_known_before_the_subtree(tmp_path):
    (tmp_path / "sub.yaml").write_text("tree: sub\nparams: {greeting: hello}\nroot: {Log: {message: '${greeting}'}}\n")
    spec = load_text(
        tmp_path,
        tree_text("""
        Sequence:
          children:
            - Log: {message: "${greeting} first"}
            - SubTree: {file: sub.yaml}
        """),
    )
    assert spec.root.children[0].ports["message"].literal == "hello first"


def test_a_port_may_not_take_the_name_of_a_node_option():
    from shokunin.runtime.node import Action
    from shokunin.runtime.ports import In

    with pytest.raises(TypeError, match="port names must be unique and not \\['name'\\]"):
        type("Clash", (Action,), {"PORTS": (In("name", str),)})


def test_a_port_type_named_by_its_dotted_path_is_checked_as_the_class():
    from fractions import Fraction

    from shokunin.runtime.ports import accepts, convert, type_name

    assert type_name("fractions.Fraction") == "Fraction"
    assert accepts(Fraction(1, 2), "fractions.Fraction")
    assert not accepts(0.5, "fractions.Fraction")
    with pytest.raises(ValueError, match="expected Fraction, got list"):  # a literal is never one
        convert([1, 2], "fractions.Fraction")


def test_a_subtree_file_outside_the_trees_folder_is_not_read_unless_its_root_is_named(tmp_path):
    (tmp_path / "trees").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "part.yaml").write_text("tree: part\nroot: AlwaysSuccess\n")
    main = tmp_path / "trees" / "main.yaml"
    for file in ("../elsewhere/part.yaml", "/etc/passwd"):
        main.write_text(tree_text(f"SubTree: {{file: {file}}}"))
        with pytest.raises(LoadError) as info:
            load_tree(main)
        assert "is outside the tree's folder and the subtree roots" in str(info.value)
        assert "root:" not in str(info.value)  # nothing of the file is quoted
    main.write_text(tree_text("SubTree: {file: ../elsewhere/part.yaml}"))
    assert load_tree(main, subtree_roots=(tmp_path / "elsewhere",)).root.children[0].type == "AlwaysSuccess"


def test_a_tree_file_over_the_size_limit_is_refused_unread(tmp_path):
    from shokunin.runtime.document import MAX_BYTES

    path = tmp_path / "huge.yaml"
    path.write_text("tree: t\nroot: AlwaysSuccess\n" + "#" * MAX_BYTES)
    with pytest.raises(LoadError, match="is larger than 10 MB"):
        load_tree(path)


def test_a_large_tree_without_aliases_is_not_mistaken_for_an_alias_bomb(tmp_path):
    values = ", ".join("0" for _ in range(250_000))  # more values than MAX_ITEMS, none repeated by an alias
    spec = load_text(tmp_path, f"tree: t\nparams: {{xs: [{values}]}}\nroot: AlwaysSuccess\n")
    assert len(spec.params["xs"]) == 250_000


@pytest.mark.parametrize(
    "text,message",
    [
        ("tree: t\nroot: !custom {Sequence: {children: [AlwaysSuccess]}}\n", ":2:7: YAML tag '!custom' is not allowed"),
        ("tree: t\nparams: {xs: !!set {a: null}}\nroot: AlwaysSuccess\n", ":2:14: YAML tag 'tag:yaml.org,2002:set'"),
        (
            '<!DOCTYPE root SYSTEM "x.dtd"><root BTCPP_format="4"><BehaviorTree ID="t">'
            '<Log message="&secret;"/></BehaviorTree></root>',
            r"tree.xml:1:\d+: a DOCTYPE \(entities, DTD\) is not allowed",
        ),
    ],
)
def test_tags_and_entities_that_would_be_dropped_are_errors_with_their_place(tmp_path, text, message):
    with pytest.raises(LoadError, match=message):
        load_text(tmp_path, text, name="tree.xml" if text.startswith("<") else "tree.yaml")


@pytest.mark.parametrize(
    "value,message",
    [
        ("&a [*a]", "recursive YAML alias"),
        ("[" * 30_000 + "]" * 30_000, "nesting deeper than 200 levels|YAML"),
        ('&a ["x","x","x","x","x","x","x","x","x"]', None),  # one alias level: fine
        (
            "".join(f"- &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]\n" for i in range(1, 10)).join(["- &l0 x\n", ""]),
            "aliases expand the document",
        ),
    ],
)
def test_set_values_go_through_the_tree_files_guards(tmp_path, capsys, value, message):
    from shokunin.cli import main

    (tmp_path / "t.yaml").write_text("tree: t\nparams: {x: 0}\nroot: AlwaysSuccess\n")
    code = main(["validate", str(tmp_path / "t.yaml"), "--set", f"x={value}"])
    if message is None:
        assert code == 0
    else:
        out = capsys.readouterr()
        assert code == 2 and re.search(message, out.out + out.err)


LIBRARY_XML = """<root BTCPP_format="4">
  <BehaviorTree ID="Count"><Script code="n += 1"/></BehaviorTree>
  <BehaviorTree ID="Twice">
    <Sequence><SubTree ID="Count" _autoremap="true"/><SubTree ID="Count" _autoremap="true"/></Sequence>
  </BehaviorTree>
</root>"""


def test_included_files_lend_their_trees_by_id_in_xml_and_yaml(tmp_path):
    """BT.CPP's ``<include path>`` (a file of several trees and no main one) and the YAML
    ``include:``; the included file's main tree is an id too, and its own subtrees find each
    other."""
    (tmp_path / "lib.xml").write_text(LIBRARY_XML)
    (tmp_path / "more.yaml").write_text("tree: bump\nroot:\n  Script: {code: 'n += 10'}\n")
    xml = """<root BTCPP_format="4" main_tree_to_execute="Main">
      <include path="lib.xml"/>
      <BehaviorTree ID="Main">
        <Sequence><Script code="n := 0"/><SubTree ID="Twice" _autoremap="true"/></Sequence>
      </BehaviorTree>
    </root>"""
    h = Harness(xml, tmp_path, name="main.xml")
    assert h.tick() == Status.SUCCESS and h.context.blackboard.entries == {"n": 2}
    yaml_text = tree_text(
        """
        Sequence:
          children:
            - Script: {code: "n := 0"}
            - SubTree: {id: Twice, _autoremap: true}
            - SubTree: {id: bump, _autoremap: true}
        """,
        extra="include: [lib.xml, more.yaml]\n",
    )
    h = Harness(yaml_text, tmp_path, name="main.yaml")
    assert h.tick() == Status.SUCCESS and h.context.blackboard.entries == {"n": 12}


def test_bad_includes_are_load_errors_with_their_place(tmp_path):
    (tmp_path / "lib.xml").write_text(LIBRARY_XML)
    (tmp_path / "loop.yaml").write_text("tree: loop\ninclude: [tree.yaml]\nroot: AlwaysSuccess\n")
    found = problems(
        tmp_path,
        tree_text(
            "SubTree: {id: Twise}",
            extra="include: [lib.xml, missing.xml, loop.yaml, ../outside.yaml, 3]\n",
        ),
    )
    text = "\n".join(found)
    assert "subtree file not found: missing.xml" in text and "subtree file not found: ../outside.yaml" in text
    assert "an include is a tree file's path, got 3" in text
    assert "unknown subtree id 'Twise' (expected Twice)" in text
    assert "loop" not in text  # an include cycle is harmless: each file is read once
    assert all(re.match(r".+:\d+:\d+: ", line) for line in found)


def test_bt_cpp_v4_remaps_by_the_port_s_own_name_and_to_the_root_in_yaml_and_xml(tmp_path):
    """``{=}`` (the entry named as the port, or as the remapped subtree entry) and ``{@key}``
    (the root's entry from any depth), in ports, subtree remaps and scripts."""
    yaml_text = tree_text(
        """
        Sequence:
          children:
            - SetBlackboard: {output_key: count, value: 5}
            - SubTree: {id: outer, count: "{=}"}
        """,
        extra="""
        subtrees:
          outer:
            root:
              Sequence:
                children:
                  - SubTree: {id: inner, total: "{count}"}
                  - SetBlackboard: {output_key: "@seen_outer", value: "{count}"}
          inner:
            root:
              Sequence:
                children:
                  - Increment: {key: total}
                  - SetBlackboard: {output_key: "{@from_inner}", value: "{total}"}
                  - Script: {code: "@scripted := total * 2"}
        """,
    )
    h = Harness(yaml_text, tmp_path)
    assert h.tick() == Status.SUCCESS
    entries = h.context.blackboard.entries
    assert (entries["count"], entries["seen_outer"], entries["from_inner"], entries["scripted"]) == (6, 6, 6, 12)
    xml = """<root BTCPP_format="4" main_tree_to_execute="Main">
      <BehaviorTree ID="Main">
        <Sequence>
          <Script code="value := 1"/>
          <SubTree ID="Child" value="{=}"/>
        </Sequence>
      </BehaviorTree>
      <BehaviorTree ID="Child">
        <Sequence>
          <Script code="value += 1"/>
          <SetBlackboard output_key="@copy" value="{value}"/>
        </Sequence>
      </BehaviorTree>
    </root>"""
    h = Harness(xml, tmp_path, name="tree.xml")
    assert h.tick() == Status.SUCCESS and h.context.blackboard.entries == {"value": 2, "copy": 2}
