"""detctl's subcommands come from one table (detctl_ros.cli.COMMANDS); a module that does not load is an error
that names it, never a subcommand that silently goes missing."""
import pytest

from detctl_ros import cli


def test_every_subcommand_loads_and_is_offered(capsys):
    commands = cli.subcommands()
    assert set(commands) == set(cli.COMMANDS)
    assert {'train', 'eval', 'plot', 'export', 'compare', 'record', 'ship'} <= set(commands)
    with pytest.raises(SystemExit):
        cli.main(['--help'])
    usage = capsys.readouterr().out
    assert all(name in usage for name in commands)


def test_a_module_that_fails_to_import_is_an_error_naming_it(tmp_path, monkeypatch, capsys):
    (tmp_path / 'broken_subcommand.py').write_text('import a_dependency_that_is_not_installed\n'
                                                  'def add_parser(sub): pass\ndef run(args): return 0\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.COMMANDS, 'broken', 'broken_subcommand')
    with pytest.raises(cli.SubcommandError, match="'broken': module broken_subcommand failed to import: "
                                                  "ModuleNotFoundError"):
        cli.subcommands()
    # the CLI says so in one line and exits 2, whichever subcommand was asked for
    assert cli.main(['eval', '--help']) == 2
    err = capsys.readouterr().err
    assert 'broken_subcommand' in err and 'a_dependency_that_is_not_installed' in err


def test_a_module_without_the_entry_points_is_an_error(tmp_path, monkeypatch):
    (tmp_path / 'half_subcommand.py').write_text('def add_parser(sub): pass\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(cli.SubcommandError, match='half_subcommand has no add_parser'):
        cli.subcommands({'half': 'half_subcommand'})
