//! The command line's help texts: each describes its own command.

use clap::CommandFactory;
use holospray_app::cli::Cli;
use std::collections::BTreeSet;

/// The `--flags` a text names.
fn flags_named(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let b = text.as_bytes();
    let mut i = 0;
    while let Some(at) = text[i..].find("--") {
        let start = i + at + 2;
        let before = (i + at).checked_sub(1).map(|k| b[k]);
        let mut end = start;
        while end < b.len()
            && (b[end].is_ascii_lowercase() || b[end] == b'-' || b[end].is_ascii_digit())
        {
            end += 1;
        }
        // `--` inside a word (an em dash written as two hyphens, a path) is not a flag.
        let name = text[start..end].trim_end_matches('-');
        if name.starts_with(|c: char| c.is_ascii_lowercase())
            && before.is_none_or(|c| !c.is_ascii_alphanumeric())
        {
            out.insert(name.to_string());
        }
        i = end.max(start);
    }
    out
}

#[test]
fn every_flag_a_help_text_names_is_its_own_commands() {
    let mut cli = Cli::command();
    cli.build();
    let mut checked = 0;
    for sub in cli.get_subcommands() {
        let own: BTreeSet<String> = sub
            .get_arguments()
            .filter_map(|a| a.get_long().map(String::from))
            .chain(["help".to_string()])
            .collect();
        let mut texts = vec![
            sub.get_about().map(|s| s.to_string()).unwrap_or_default(),
            sub.get_long_about().map(|s| s.to_string()).unwrap_or_default(),
        ];
        for a in sub.get_arguments() {
            texts.push(a.get_help().map(|s| s.to_string()).unwrap_or_default());
            texts.push(a.get_long_help().map(|s| s.to_string()).unwrap_or_default());
        }
        for text in &texts {
            for flag in flags_named(text) {
                assert!(
                    own.contains(&flag),
                    "`holospray {} --help` names --{flag}, which is not one of its options: {text:?}",
                    sub.get_name()
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 20, "only {checked} flags named in all help texts");
}

#[test]
fn the_flag_finder_finds_flags_and_only_flags() {
    let f = flags_named("give --out DIR (or --no-record); a--b and x --- y, --tls.");
    assert_eq!(f.into_iter().collect::<Vec<_>>(), ["no-record", "out", "tls"]);
}
