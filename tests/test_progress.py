import io

from pbjax.progress import Progress


def test_progress_counts_and_ends_line():
    s = io.StringIO()
    bar = Progress(4, initial=1, stream=s, width=8)
    bar.update(1, "two")
    assert "2/4" in s.getvalue() and "####" in s.getvalue()
    bar.close()  # stopped early: the line is ended
    assert s.getvalue().endswith("\n")
    s2 = io.StringIO()
    done = Progress(2, stream=s2)
    done.update(2)
    done.close()
    assert s2.getvalue().count("\n") == 1 and "2/2" in s2.getvalue()
    quiet = io.StringIO()
    Progress(3, enabled=False, stream=quiet).update(3)
    assert quiet.getvalue() == ""
