from fesapp.cli import main


def test_top_level_db_reaches_the_subcommand(tmp_path, capsys):
    url = f"sqlite:///{tmp_path}/missing.db"
    assert main(["--db", url, "db", "check"]) != 0
    assert str(tmp_path / "missing.db") in capsys.readouterr().err  # not the default file


def test_conflicting_or_useless_db_is_refused(tmp_path, capsys):
    a, b = f"sqlite:///{tmp_path}/a.db", f"sqlite:///{tmp_path}/b.db"
    assert main(["--db", a, "db", "check", "--db", b]) == 2
    assert "--db given twice" in capsys.readouterr().err
    assert main(["--db", a, "simulate", "--trials", "1"]) == 2
    assert "simulate takes no --db" in capsys.readouterr().err
