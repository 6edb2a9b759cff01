//! Standard output that never panics. `println!` panics when stdout is closed or full; opde's
//! output goes through [`outln!`] instead: a closed pipe (`opde … | head`) ends the program
//! quietly, any other write error (`> /dev/full`) prints one line and exits 1.

use std::io::Write;

/// Writes formatted text to stdout, handling a failed write as described in the module docs.
pub fn write_out(args: std::fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_fmt(args).and_then(|()| out.flush()) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        eprintln!("error: cannot write the output: {e}");
        std::process::exit(1);
    }
}

/// `println!` for opde's output (see the module docs).
macro_rules! outln {
    () => { $crate::out::write_out(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::write_out(format_args!("{}\n", format_args!($($arg)*))) };
}

pub(crate) use outln;

/// A progress bar of `len` steps in the commands' one style (`template`: indicatif's).
pub fn bar(len: u64, template: &str) -> anyhow::Result<indicatif::ProgressBar> {
    let style = indicatif::ProgressStyle::with_template(template)?.progress_chars("=> ");
    Ok(indicatif::ProgressBar::new(len).with_style(style))
}

/// A library's `progress(done, total)` shown on `bar`.
pub fn moves(bar: &indicatif::ProgressBar) -> impl Fn(usize, usize) + Sync + '_ {
    |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    }
}
