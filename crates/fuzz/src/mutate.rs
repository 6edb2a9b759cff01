//! Structure-aware mutations. Text numbers (header counts, sizes, JSON values, matrix entries)
//! are replaced by values that break arithmetic (0, −1, 2³²+1, 2⁶²+1, 2⁶⁴−1, 1e39, NaN, …);
//! binary words by the same as little- and big-endian integers and float bit patterns; files are
//! truncated, bytes flipped, chunks and lines deleted or repeated, JSON values swapped for
//! strings, nulls and empty containers.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Numbers that break sizes, counts and finite checks.
pub const INTERESTING_TEXT: &[&str] = &[
    "0",
    "-1",
    "1",
    "2",
    "3",
    "-0",
    "0.5",
    "3.9",
    "255",
    "65535",
    "65536",
    "100000",
    "1000000000",
    "2147483647",
    "4294967295",
    "4294967296",
    "1000000000000",
    "4611686018427387905",
    "18446744073709551615",
    "18446744073709551616",
    "1e12",
    "1e39",
    "-1e39",
    "1e-30",
    "1e308",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "\"0.1\"",
    "null",
    "[]",
    "{}",
];

const INTERESTING_U32: &[u32] = &[
    0,
    1,
    2,
    3,
    0x7f,
    0xff,
    0xffff,
    0x10000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
    0x7fc0_0000, // f32 NaN
    0x7f80_0000, // f32 +inf
    0x7f7f_ffff, // f32 max
    0x5368_d4a5, // 1e12 as f32
];

/// The byte ranges of text numbers: digits with an optional sign, point and exponent.
pub fn number_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let starts = bytes[i].is_ascii_digit()
            || (matches!(bytes[i], b'-' | b'+')
                && bytes.get(i + 1).is_some_and(u8::is_ascii_digit));
        let after_word = i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_');
        if starts && !after_word {
            let start = i;
            i += 1;
            while i < bytes.len()
                && (bytes[i].is_ascii_digit()
                    || matches!(bytes[i], b'.' | b'e' | b'E')
                    || (matches!(bytes[i], b'-' | b'+') && matches!(bytes[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

fn line_starts(bytes: &[u8]) -> Vec<usize> {
    std::iter::once(0)
        .chain(
            bytes
                .iter()
                .enumerate()
                .filter(|(_, b)| **b == b'\n')
                .map(|(i, _)| i + 1),
        )
        .filter(|&i| i < bytes.len())
        .collect()
}

/// The end of a text header (PLY's `end_header`, PCD's `DATA` line, NPY's dict), where the
/// numbers that size everything live; the whole file for text formats.
fn header_end(bytes: &[u8], is_text: bool) -> usize {
    if is_text {
        return bytes.len();
    }
    for marker in [&b"end_header"[..], b"DATA ", b"}"] {
        if let Some(p) = bytes
            .windows(marker.len())
            .take(1 << 16)
            .position(|w| w == marker)
        {
            return (p + marker.len() + 24).min(bytes.len());
        }
    }
    bytes.len().min(256)
}

/// One mutation of `input`; `is_text` enables the line-level mutations.
pub fn mutate_once(rng: &mut ChaCha8Rng, input: &[u8], is_text: bool) -> Vec<u8> {
    let mut out = input.to_vec();
    if out.is_empty() {
        return b"0".to_vec();
    }
    match rng.random_range(0..10) {
        // A text number (header count, JSON value) replaced by an interesting one.
        0..=2 => {
            let spans: Vec<_> = number_spans(&out[..header_end(&out, is_text)]);
            if spans.is_empty() {
                return mutate_once(rng, input, false);
            }
            let (a, b) = spans[rng.random_range(0..spans.len())];
            let old = std::str::from_utf8(&out[a..b]).unwrap_or("1").to_string();
            let new = match rng.random_range(0..6) {
                0 => old
                    .parse::<f64>()
                    .map_or("0".into(), |v| format!("{}", v * 1000.0)),
                1 => old
                    .parse::<i128>()
                    .map_or("-1".into(), |v| format!("{}", v + 1)),
                _ => INTERESTING_TEXT[rng.random_range(0..INTERESTING_TEXT.len())].to_string(),
            };
            out.splice(a..b, new.into_bytes());
        }
        // Truncation: anywhere, or just past the header.
        3 => {
            let at = if rng.random_bool(0.5) {
                rng.random_range(0..out.len())
            } else {
                let h = header_end(&out, is_text);
                rng.random_range(h.saturating_sub(8)..=h.min(out.len()))
            };
            out.truncate(at);
        }
        // A binary word overwritten with an interesting value.
        4 => {
            let v = INTERESTING_U32[rng.random_range(0..INTERESTING_U32.len())];
            let bytes = if rng.random_bool(0.5) {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            let at = rng.random_range(0..out.len());
            for (k, b) in bytes.iter().enumerate() {
                if let Some(slot) = out.get_mut(at + k) {
                    *slot = *b;
                }
            }
        }
        // Byte flips.
        5 => {
            for _ in 0..rng.random_range(1..=8) {
                let at = rng.random_range(0..out.len());
                out[at] = rng.random();
            }
        }
        // A chunk deleted or repeated.
        6 => {
            let a = rng.random_range(0..out.len());
            let b = (a + rng.random_range(1..=64)).min(out.len());
            if rng.random_bool(0.5) {
                out.drain(a..b);
            } else {
                let chunk = out[a..b].to_vec();
                out.splice(b..b, chunk);
            }
        }
        // A line deleted, repeated or swapped (text formats and text headers).
        7 | 8 => {
            let starts = line_starts(&out[..header_end(&out, is_text)]);
            if starts.len() < 2 {
                return mutate_once(rng, input, false);
            }
            let i = rng.random_range(0..starts.len() - 1);
            let (a, b) = (starts[i], starts[i + 1]);
            match rng.random_range(0..3) {
                0 => {
                    out.drain(a..b);
                }
                1 => {
                    let line = out[a..b].to_vec();
                    out.splice(b..b, line);
                }
                _ => {
                    let j = rng.random_range(0..starts.len() - 1);
                    let (c, d) = (starts[j], starts[j + 1]);
                    if d <= a {
                        let (first, second) = (out[c..d].to_vec(), out[a..b].to_vec());
                        out.splice(a..b, first);
                        out.splice(c..d, second);
                    }
                }
            }
        }
        // Every text number of the header scaled (metres for millimetres, say), or one
        // header number blown up, or a field keyword dropped.
        _ => {
            let spans = number_spans(&out[..header_end(&out, is_text)]);
            if spans.is_empty() {
                return mutate_once(rng, input, false);
            }
            let factor = [0.001f64, 1000.0, -1.0, 0.0][rng.random_range(0..4)];
            for &(a, b) in spans.iter().rev().take(64) {
                let old = std::str::from_utf8(&out[a..b]).unwrap_or("0");
                if let Ok(v) = old.parse::<f64>() {
                    out.splice(a..b, format!("{}", v * factor).into_bytes());
                }
            }
        }
    }
    out
}

/// One to three mutations stacked.
pub fn mutate(rng: &mut ChaCha8Rng, input: &[u8], is_text: bool) -> Vec<u8> {
    let mut out = mutate_once(rng, input, is_text);
    for _ in 0..rng.random_range(0..=2) {
        out = mutate_once(rng, &out, is_text);
    }
    out
}
