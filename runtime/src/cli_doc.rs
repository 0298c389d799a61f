//! The command-line reference in Markdown, rendered from the binaries' own
//! [`clap::Command`]s so that it cannot drift from them: for each command and
//! subcommand a heading (an mdBook anchor such as `#teleop-sim`), its description, its
//! usage line and its arguments and options with their value names, help, defaults,
//! possible values and whether they are required.
//!
//! The output depends on nothing but the commands: no terminal width, no colours.

use clap::{Arg, ArgAction, Command};
use std::fmt::Write;

/// The whole page: a `# title`, the `intro` paragraph, a list linking every binary,
/// then each binary's reference (headed `##`, its subcommands `###`, and so on),
/// ending in one newline.
pub fn page(title: &str, intro: &str, commands: impl IntoIterator<Item = Command>) -> String {
    let commands: Vec<Command> = commands.into_iter().collect();
    let mut out = format!("# {title}\n\n{intro}\n\n");
    for c in &commands {
        let about = c.get_about().map(|a| format!(": {}", escape(&a.to_string()))).unwrap_or_default();
        let _ = writeln!(out, "- [{}](#{}){about}", c.get_name(), anchor(c.get_name()));
    }
    for c in commands {
        out.push('\n');
        out.push_str(markdown(c, 2).trim_end());
        out.push('\n');
    }
    out
}

/// The reference of `command` and, after it, of each of its visible subcommands, with
/// `command`'s heading at `level` (`2` for `##`). The command's name is its binary's.
pub fn markdown(command: Command, level: usize) -> String {
    let name = command.get_name().to_string();
    let mut command = without_help_subcommand(command.bin_name(name));
    command.build();
    let mut out = String::new();
    write_command(&mut out, &command, level);
    out
}

/// The mdBook anchor of a heading: lowercase, spaces as dashes, other punctuation
/// dropped.
pub fn anchor(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// `command` without clap's generated `help` subcommand, at every level (the reference
/// lists `--help` once, in its introduction).
fn without_help_subcommand(command: Command) -> Command {
    let names: Vec<String> = command.get_subcommands().map(|s| s.get_name().to_string()).collect();
    names.iter().fold(command.disable_help_subcommand(true), |c, n| c.mut_subcommand(n, without_help_subcommand))
}

fn write_command(out: &mut String, command: &Command, level: usize) {
    let name = command.get_bin_name().unwrap_or(command.get_name()).to_string();
    let _ = writeln!(out, "{} {name}\n", "#".repeat(level.min(6)));
    if let Some(about) = command.get_long_about().or(command.get_about()) {
        let _ = writeln!(out, "{}\n", paragraphs(&about.to_string()).join("\n\n"));
    }
    let usage = command.clone().render_usage().to_string();
    let usage = usage.strip_prefix("Usage: ").unwrap_or(&usage).trim();
    let _ = writeln!(out, "```text\n{usage}\n```\n");

    let subcommands: Vec<&Command> = command.get_subcommands().filter(|s| !s.is_hide_set()).collect();
    if !subcommands.is_empty() {
        out.push_str("Commands:\n\n");
        for sub in &subcommands {
            let full = sub.get_bin_name().unwrap_or(sub.get_name());
            let about = sub.get_about().map(|a| escape(&a.to_string())).unwrap_or_default();
            let _ = writeln!(out, "- [`{}`](#{}): {about}", sub.get_name(), anchor(full));
        }
        out.push('\n');
    }
    let shown = |a: &&Arg| !a.is_hide_set() && !is_help_or_version(a);
    let positionals: Vec<&Arg> = command.get_positionals().filter(shown).collect();
    let options: Vec<&Arg> = command.get_arguments().filter(|a| !a.is_positional()).filter(shown).collect();
    for (label, args) in [("Arguments", positionals), ("Options", options)] {
        if args.is_empty() {
            continue;
        }
        let _ = writeln!(out, "{label}:\n");
        for arg in args {
            write_arg(out, arg);
        }
        out.push('\n');
    }
    for sub in subcommands {
        write_command(out, sub, level + 1);
    }
}

fn is_help_or_version(arg: &Arg) -> bool {
    matches!(arg.get_action(), ArgAction::Help | ArgAction::HelpShort | ArgAction::HelpLong | ArgAction::Version)
}

/// One list item: the argument as typed, then its help, default, possible values.
fn write_arg(out: &mut String, arg: &Arg) {
    let takes_values = arg.get_action().takes_values();
    let mut item = format!("`{}`", spelling(arg));
    let mut notes = Vec::new();
    if arg.is_required_set() {
        notes.push("required".to_string());
    }
    if matches!(arg.get_action(), ArgAction::Append) {
        notes.push("repeatable".to_string());
    }
    if let Some(delimiter) = arg.get_value_delimiter() {
        notes.push(format!("values separated by `{delimiter}`"));
    }
    if !notes.is_empty() {
        let _ = write!(item, " ({})", notes.join(", "));
    }
    let help = arg.get_long_help().or(arg.get_help()).map(|h| h.to_string()).unwrap_or_default();
    let mut text = paragraphs(&help);
    let mut tail = Vec::new();
    let defaults = arg.get_default_values();
    if takes_values && !defaults.is_empty() {
        tail.push(format!("Default: {}.", code_list(defaults.iter().map(|d| d.to_string_lossy()))));
    }
    let values: Vec<_> = if takes_values { arg.get_possible_values() } else { Vec::new() };
    let values: Vec<_> = values.into_iter().filter(|v| !v.is_hide_set()).collect();
    let described = values.iter().any(|v| v.get_help().is_some());
    if !values.is_empty() && !described {
        tail.push(format!("Possible values: {}.", code_list(values.iter().map(|v| v.get_name().into()))));
    }
    if !tail.is_empty() {
        match text.last_mut() {
            Some(last) => {
                last.push_str(if last.ends_with(['.', '!', '?', ':']) { " " } else { ". " });
                last.push_str(&tail.join(" "));
            }
            None => text.push(tail.join(" ")),
        }
    }
    let _ = writeln!(out, "- {item}{}{}", if text.is_empty() { "" } else { ": " }, text.join("\n\n  "));
    if described {
        out.push_str("\n  Possible values:\n\n");
        for v in values {
            let help = v.get_help().map(|h| format!(": {}", escape(&h.to_string()))).unwrap_or_default();
            let _ = writeln!(out, "  - `{}`{help}", v.get_name());
        }
        out.push('\n');
    }
}

/// The argument as a user types it: `<SCENARIO>`, `-o, --out <OUT>`, `--live [<ADDR>]`.
fn spelling(arg: &Arg) -> String {
    let names: Vec<String> = match arg.get_value_names() {
        Some(names) => names.iter().map(|n| n.to_string()).collect(),
        None => vec![arg.get_id().as_str().to_uppercase()],
    };
    let value = names.iter().map(|n| format!("<{n}>")).collect::<Vec<_>>().join(" ");
    if arg.is_positional() {
        let many = matches!(arg.get_action(), ArgAction::Append);
        return if many { format!("{value}...") } else { value };
    }
    let mut flags = Vec::new();
    if let Some(short) = arg.get_short() {
        flags.push(format!("-{short}"));
    }
    if let Some(long) = arg.get_long() {
        flags.push(format!("--{long}"));
    }
    let mut spelled = flags.join(", ");
    if arg.get_action().takes_values() {
        let optional = arg.get_num_args().is_some_and(|n| n.min_values() == 0);
        let _ = if optional { write!(spelled, " [{value}]") } else { write!(spelled, " {value}") };
    }
    spelled
}

/// Text's paragraphs (separated by blank lines), each escaped onto one line.
fn paragraphs(text: &str) -> Vec<String> {
    text.split("\n\n").map(|p| escape(p.trim())).filter(|p| !p.is_empty()).collect()
}

/// Words in backticks, separated by commas.
fn code_list<'a>(words: impl Iterator<Item = std::borrow::Cow<'a, str>>) -> String {
    words.map(|w| format!("`{w}`")).collect::<Vec<_>>().join(", ")
}

/// Help text as Markdown: outside code spans, the characters Markdown would take for
/// HTML or emphasis (`<`, `>`, `*`, `\`) are escaped; a paragraph's lines become one.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut in_code = false;
    for c in text.chars() {
        match c {
            '`' => in_code = !in_code,
            '<' | '>' | '*' | '\\' if !in_code => out.push('\\'),
            '\n' => {
                out.push(' ');
                continue;
            }
            _ => {}
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{builder::PossibleValue, Arg, Command};

    fn tool() -> Command {
        Command::new("tool").about("Does things").version("1").subcommand_required(true).subcommand(
            Command::new("make")
                .about("Make a thing")
                .long_about("Make a thing.\n\nIn `out/<name>` from *parts*.")
                .arg(Arg::new("scenario").value_name("SCENARIO").required(true).help("The scenario file"))
                .arg(Arg::new("out").long("out").short('o').help("Where to write").default_value("runs"))
                .arg(
                    Arg::new("to")
                        .long("to")
                        .help("The format")
                        .value_parser([PossibleValue::new("csv"), PossibleValue::new("mcap")]),
                )
                .arg(
                    Arg::new("link")
                        .long("link")
                        .value_parser([PossibleValue::new("quic").help("QUIC"), PossibleValue::new("tls").help("TLS")]),
                )
                .arg(Arg::new("grid").long("grid").value_name("KEY=VALUES").action(ArgAction::Append))
                .arg(Arg::new("live").long("live").value_name("ADDR").num_args(0..=1).default_missing_value("::1"))
                .arg(Arg::new("fast").long("fast").action(ArgAction::SetTrue).help("Go fast"))
                .arg(Arg::new("secret").long("secret").hide(true)),
        )
    }

    #[test]
    fn a_command_and_its_subcommands_in_markdown() {
        let want = "\
## tool

Does things

```text
tool <COMMAND>
```

Commands:

- [`make`](#tool-make): Make a thing

### tool make

Make a thing.

In `out/<name>` from \\*parts\\*.

```text
tool make [OPTIONS] <SCENARIO>
```

Arguments:

- `<SCENARIO>` (required): The scenario file

Options:

- `-o, --out <OUT>`: Where to write. Default: `runs`.
- `--to <TO>`: The format. Possible values: `csv`, `mcap`.
- `--link <LINK>`

  Possible values:

  - `quic`: QUIC
  - `tls`: TLS

- `--grid <KEY=VALUES>` (repeatable)
- `--live [<ADDR>]`
- `--fast`: Go fast

";
        assert_eq!(markdown(tool(), 2), want);
    }

    #[test]
    fn anchors_are_mdbook_s() {
        assert_eq!(anchor("teleop sim"), "teleop-sim");
        assert_eq!(anchor("channel-emulator"), "channel-emulator");
        assert_eq!(anchor("Command-line reference"), "command-line-reference");
    }

    #[test]
    fn a_page_links_every_binary() {
        let page = page("CLI", "Generated.", [tool(), Command::new("other").about("Another")]);
        assert!(page.starts_with(
            "# CLI\n\nGenerated.\n\n- [tool](#tool): Does things\n- [other](#other): Another\n\n## tool\n"
        ));
        assert!(page.contains("- `--fast`: Go fast\n\n## other\n"), "{page}");
        assert!(page.ends_with("\n## other\n\nAnother\n\n```text\nother\n```\n"), "{page}");
    }
}
