//! Fields of a `/proc/PID/stat` (or `/proc/thread-self/stat`) line, as proc(5) numbers them:
//! the one parser of the processes' and the tools' readings (safety-core's page faults, the
//! soak's process tree, a test's CPU time). The command name (field 2) is in parentheses and may
//! hold spaces and parentheses itself, so the numbered fields are counted from the last `)`.
//! It parses text only; the caller reads the file.

/// The command name (field 2), without its parentheses.
pub fn command(stat: &str) -> Option<&str> {
    stat.get(stat.find('(')?.checked_add(1)?..stat.rfind(')')?)
}

/// Field `n` (numbered from 1 as in proc(5); 3 and above, the fields after the command name),
/// parsed; None when the line has no such field or it does not parse as a `T`.
pub fn field<T: core::str::FromStr>(stat: &str, n: usize) -> Option<T> {
    let after_command = stat.get(stat.rfind(')')?.checked_add(1)?..)?;
    after_command
        .split_whitespace()
        .nth(n.checked_sub(3)?)?
        .parse()
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line as the kernel writes it (fields 1-17 of a real one, by hand), its command name
    /// holding a space and a parenthesis.
    const LINE: &str = "4242 (safety (core) S 17 4242 4242 0 -1 4194560 1234 0 7 0 55 21 0 0\n";

    #[test]
    fn fields_are_counted_from_the_last_parenthesis() {
        assert_eq!(command(LINE), Some("safety (core"));
        assert_eq!(field::<char>(LINE, 3), Some('S'));
        assert_eq!(field::<u32>(LINE, 4), Some(17)); // ppid
        assert_eq!(field::<u64>(LINE, 10), Some(1234)); // minflt
        assert_eq!(field::<u64>(LINE, 12), Some(7)); // majflt
        assert_eq!(field::<u64>(LINE, 14), Some(55)); // utime
        assert_eq!(field::<u64>(LINE, 15), Some(21)); // stime
    }

    #[test]
    fn what_is_not_there_is_none() {
        assert_eq!(field::<u64>(LINE, 2), None);
        assert_eq!(field::<u64>(LINE, 40), None);
        assert_eq!(field::<u64>(LINE, 3), None); // 'S' is no number
        assert_eq!(field::<u64>("no command name", 3), None);
        assert_eq!(command("4242 no parentheses"), None);
        assert_eq!(command(")("), None);
    }
}
