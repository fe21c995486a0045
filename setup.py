"""Build hook: the gettext catalogs (``app/i18n/locale/*/LC_MESSAGES/*.po``) are compiled
to ``.mo`` into the built package, so an installed fertibench has them (the Makefile
compiles them in place for the editable install the README's commands use). Everything
else is declared in pyproject.toml."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithCatalogs(build_py):
    def run(self) -> None:
        super().run()
        from babel.messages.mofile import write_mo
        from babel.messages.pofile import read_po

        for po in Path("app/i18n/locale").glob("*/LC_MESSAGES/*.po"):
            mo = Path(self.build_lib) / po.with_suffix(".mo")
            mo.parent.mkdir(parents=True, exist_ok=True)
            with po.open("rb") as src, mo.open("wb") as dst:
                write_mo(dst, read_po(src))


setup(cmdclass={"build_py": BuildPyWithCatalogs})
