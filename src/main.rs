//! `vs3d` command line: parse, dispatch, report errors once.

use vs3d::cli;

use clap::Parser;

fn main() {
    // `--config FILE.toml` becomes flags before clap parses (src/cli/config.rs).
    let argv = match cli::expand_config(std::env::args_os().collect()) {
        Ok(a) => a,
        Err(e) => {
            cli::out::stderr(format_args!("error: {e:#}\n"));
            std::process::exit(1);
        }
    };
    let args = cli::Cli::parse_from(argv);
    // Printing never panics (a closed pipe, a full disk): see `cli::out`.
    let code = match args.run() {
        Ok(code) => code,
        Err(e) => {
            cli::out::stderr(format_args!("error: {e:#}\n"));
            // A run ended by a stop signal exits as the shell reports one (128 + its number).
            e.chain()
                .find_map(|c| c.downcast_ref::<vs3d::robot::signals::Interrupted>())
                .map_or(1, |i| i.exit_code())
        }
    };
    std::process::exit(cli::out::exit_code(code));
}
