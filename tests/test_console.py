"""Progress bars only where a person watches, and numbers for a person at 4 significant digits (issue 17)."""

import io

from lpvctrl.console import fmt, progress_bar, progress_option, wants_bar


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_fmt_four_significant_digits():
    assert fmt(0.3023515617178606) == "0.3024"
    assert fmt(0.44999999999999996) == "0.45"
    assert fmt(10.49971) == "10.5" and fmt(3.7963) == "3.796"
    assert fmt(float("inf")) == "inf" and fmt(float("-inf")) == "-inf" and fmt(float("nan")) == "nan"
    assert fmt("grad") == "grad" and fmt(None) == "None"


def test_bars_only_on_a_terminal_unless_forced(capsys):
    assert wants_bar(True, _Tty()) and not wants_bar(True, io.StringIO())
    assert wants_bar("always", io.StringIO())
    assert not wants_bar(False, _Tty()) and not wants_bar(None, _Tty())
    # pytest's captured stderr is no terminal: no bar, nothing written
    assert progress_bar(True, 10, "x", "step") is None
    bar = progress_bar("always", 10, "forced", "step", mininterval=0)
    bar.update(10)
    bar.close()
    assert "forced" in capsys.readouterr().err


def test_progress_option_from_flags():
    class A:
        quiet = False
        progress = False

    a = A()
    assert progress_option(a) is True
    a.progress = True
    assert progress_option(a) == "always"
    a.quiet = True
    assert progress_option(a) is False
