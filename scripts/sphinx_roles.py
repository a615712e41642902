"""A griffe extension of the docs site: the docstrings' Sphinx roles as links.

The docstrings cross-reference with Sphinx's Python roles (:func:`name`, :class:`~pkg.mod.Name`,
:mod:, :data:, :attr:, :meth:, :exc:, :obj:, :const:, also as :py:func: and so on). MkDocs shows
them literally; this extension (loaded by mkdocstrings-python, ``extensions:`` in mkdocs.yml) turns
each into an autorefs cross-reference to the object's full path before the docstring is rendered.
The name resolves as Sphinx resolves it: a full path, else relative to the docstring's object, its
class (inherited members too) and its module (their members and imports); ``~`` shows only the last
part of the name, ``title <name>`` shows the title.

A name that resolves to nothing in the project's packages is a warning naming the file, line and
role, so ``mkdocs build --strict`` fails on it; so does a role the extension does not know. A name of
the project is a link wherever the site documents that object, and code where it does not (a module
or a helper the API reference leaves out, a private name). A name that resolves outside the project
(the standard library, fmpy) is shown as code. Only the docstrings the site can show are read:
those of public objects (no part of the path starts with ``_``).
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

#: the Python roles of Sphinx's Python domain that name an object
ROLES = ("func", "class", "mod", "data", "attr", "meth", "exc", "obj", "const")
#: a role anywhere in a docstring: :role:`text` or :py:role:`text`
ROLE = re.compile(r"(?<![\w`]):(?:py:)?(?P<role>[a-z]+):`(?P<text>[^`]+)`")
#: the text of a role this extension links: ``~`` and a dotted Python name, or ``title <name>``
NAME = re.compile(r"(?:(?P<short>~?)|(?P<title>[^<>]+?)\s*<)"
                  r"(?P<name>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?(title)>)")


class SphinxRoles(griffe.Extension):
    """Sphinx roles in the docstrings of ``packages`` become autorefs cross-references.

    Parameters
    ----------
    packages
        The top-level packages whose names must resolve (a role naming any other package is
        shown as code); default: the packages loaded.
    """

    def __init__(self, packages: list[str] | None = None) -> None:
        super().__init__()
        self.packages = tuple(packages or ())

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        """Rewrite the roles of every docstring in ``pkg`` once the package is loaded."""
        for obj in _objects(pkg):
            if obj.docstring is not None and not any(p.startswith("_") for p in obj.path.split(".")):
                obj.docstring.value = self._rewrite(obj, obj.docstring, loader)

    def _rewrite(self, obj: griffe.Object, docstring: griffe.Docstring, loader: griffe.GriffeLoader) -> str:
        text = docstring.value

        def where(match: re.Match) -> str:
            line = (docstring.lineno or 0) + text.count("\n", 0, match.start())
            return f"{obj.filepath}:{line}: {match.group(0)} in the docstring of {obj.path}"

        def replace(match: re.Match) -> str:
            role, body = match.group("role"), match.group("text")
            name = NAME.fullmatch(body)
            if role not in ROLES or name is None:
                griffe.logger.warning(f"{where(match)}: not a Python cross-reference this site links "
                                      f"(accepted: :{':, :'.join(ROLES)}: with a dotted name, "
                                      f"~name to show its last part, or title <name>)")
                return f"`{body}`"
            shown = name.group("title") or name.group("name")
            if name.group("short"):
                shown = shown.rsplit(".", 1)[-1]
            path = self._resolve(obj, name.group("name"), loader)
            if path is None:
                griffe.logger.warning(f"{where(match)}: names nothing in {', '.join(self._packages(loader))} "
                                      f"(accepted: a full path, or a name in the scope of {obj.path}: its "
                                      f"members, its class's, its module's and their imports)")
                return f"`{shown}`"
            if path.split(".", 1)[0] not in self._packages(loader) or any(
                    part.startswith("_") for part in path.split(".")):
                return f"`{shown}`"
            # optional: a link where the site documents the object, else the code as it is
            return f'<autoref identifier="{path}" optional><code>{html.escape(shown)}</code></autoref>'


        return ROLE.sub(replace, text)

    def _packages(self, loader: griffe.GriffeLoader) -> tuple[str, ...]:
        return self.packages or tuple(loader.modules_collection.members)

    def _resolve(self, obj: griffe.Object, name: str, loader: griffe.GriffeLoader) -> str | None:
        """The full path ``name`` stands for in ``obj``'s scope; a path outside the project as it
        is; None if it names nothing in the project."""
        head, _, rest = name.partition(".")
        if head in self._packages(loader):
            path = name
        else:
            try:
                path = obj.resolve(head) + (f".{rest}" if rest else "")
            except griffe.NameResolutionError:
                classes = [o for o in (obj, *_parents(obj)) if o.is_class]
                owner = next((c for c in classes if head in c.all_members), None)
                if owner is None:
                    return None
                path = f"{owner.path}.{name}"
        root = path.split(".", 1)[0]
        if root not in self._packages(loader):
            return path
        if root not in loader.modules_collection.members:
            loader.load(root)
        try:
            target = loader.modules_collection[path]
            return target.final_target.path if target.is_alias else target.path
        except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None


def _parents(obj: griffe.Object):
    while obj.parent is not None:
        obj = obj.parent
        yield obj


def _objects(obj: griffe.Object):
    """``obj`` and every object defined in it (aliases, the imported names, are not)."""
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)
