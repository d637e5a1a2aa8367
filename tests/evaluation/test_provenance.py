from motionmae_core.evaluation import provenance


def test_a_table_names_the_commit_the_run_started_from(monkeypatch):
    """The commit is read once, when the module is imported: a table written at the end of a long run names
    the code the run imported even if a commit lands meanwhile (git is not asked again)."""
    started_from = provenance.git_commit()

    def git_asked_again(*args, **kwargs):
        raise AssertionError("git asked again")

    monkeypatch.setattr(provenance.subprocess, "run", git_asked_again)
    assert provenance.git_commit() == started_from
    assert provenance.provenance_line().startswith(f"commit {started_from}; hardware: ")
    assert started_from != "unknown"
