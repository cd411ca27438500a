//! SMART's Landmark Extractor (Sec. 3.3.1) and its Extraction Success Rate (Sec. 5.2).
//!
//! The paper prompts GPT-3 for the ordered landmarks of an instruction. No language model can
//! be downloaded here, so the landmarks come from one of two sources ([`LandmarkSource`]):
//!
//! - `annotations`: the FILD-Nav-style annotations stored in every episode (the primary
//!   landmark names, in order);
//! - `rules`: [`rules_extract`], a hand-written English noun-phrase chunker standing in for
//!   the LLM and for the paper's non-learning baseline (spaCy base noun phrases minus some
//!   pre-defined words). It reads English only: an instruction in another language is an
//!   error ([`LandmarkError::Language`]), which ESR reports as "not covered".
//!
//! ESR: the paper's formula did not survive in the text; it names phi = longest common
//! subsequence and |.| = list length over the extracted list L and the ground truth L^. vln
//! uses `|LCS(L, L^)| / max(|L|, |L^|)` ([`esr`]), which is 1 only for the exact sequence and
//! falls both for missed landmarks and for extra ones (dividing by |L^| alone would reward
//! extracting every noun); [`esr_recall`] (`|LCS| / |L^|`) is reported beside it. Two
//! landmarks are equal when their [`normalise`]d forms are.

use crate::format::episodes::Episode;
use std::fmt;
use std::str::FromStr;

/// Where the landmark sequence of an instruction comes from (agent option / CLI value).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandmarkSource {
    /// The episode's stored landmark annotations.
    Annotations,
    /// The rule-based English noun-phrase extractor ([`rules_extract`]).
    Rules,
}

impl LandmarkSource {
    pub const ALL: [LandmarkSource; 2] = [LandmarkSource::Annotations, LandmarkSource::Rules];

    pub fn name(self) -> &'static str {
        match self {
            LandmarkSource::Annotations => "annotations",
            LandmarkSource::Rules => "rules",
        }
    }
}

impl fmt::Display for LandmarkSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LandmarkSource {
    type Err = LandmarkError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|x| x.name() == s).ok_or_else(|| LandmarkError::UnknownSource { value: s.to_string() })
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LandmarkError {
    #[error("unknown landmark extractor `{value}` (expected annotations or rules)")]
    UnknownSource { value: String },
    /// The episode has no landmark annotations (a file converted without them).
    #[error("episode {episode_id} has no landmark annotations")]
    NoAnnotations { episode_id: String },
    /// The rules extractor reads English only.
    #[error("episode {episode_id}: the rules landmark extractor reads English only, not `{language}`")]
    Language { episode_id: String, language: String },
}

/// The ordered landmarks of an episode's instruction from `source`.
pub fn extract(episode: &Episode, source: LandmarkSource) -> Result<Vec<String>, LandmarkError> {
    match source {
        LandmarkSource::Annotations => {
            if episode.landmarks.is_empty() {
                return Err(LandmarkError::NoAnnotations { episode_id: episode.episode_id.clone() });
            }
            Ok(episode.landmarks.iter().map(|l| l.name.clone()).collect())
        }
        LandmarkSource::Rules => {
            let language = &episode.instruction.language;
            if !is_english(language) {
                return Err(LandmarkError::Language { episode_id: episode.episode_id.clone(), language: language.clone() });
            }
            Ok(rules_extract(&episode.instruction.instruction_text))
        }
    }
}

/// Whether a BCP-47 tag is English ("en", "en-US", "en-IN").
pub fn is_english(tag: &str) -> bool {
    let primary = tag.split(['-', '_']).next().unwrap_or("");
    primary.eq_ignore_ascii_case("en")
}

// ---------------------------------------------------------------------------------------------
// The rule-based extractor.

/// Word classes of the hand-written lexicon. Everything not in it is an open-class word
/// (`Content`: a noun or an adjective); context then turns some of those into verbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    /// Articles, demonstratives, possessives, quantifiers: start a noun phrase, not part of it.
    Det,
    /// Cardinal numbers: like determiners.
    Num,
    /// Ordinals and positional adjectives ("second", "next", "other"): part of a noun phrase,
    /// never its head.
    Mod,
    Prep,
    Conj,
    /// Subject pronouns and contractions ("you", "you'll"): the next open word is a verb.
    Subj,
    Pron,
    Aux,
    Adv,
    /// left, right, compass directions.
    Dir,
    Verb,
    Content,
    /// . ! ? ; :
    Stop,
    /// , ( ) quotes, dashes
    Comma,
}

const DETERMINERS: &[&str] = &[
    "the", "a", "an", "this", "these", "those", "another", "each", "every", "some", "any", "both", "either", "neither", "your", "my", "our",
    "their", "his", "her", "its", "no", "all", "few", "several", "many", "such",
];
const NUMBERS: &[&str] = &[
    "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve", "fifteen", "twenty", "thirty", "fifty",
    "hundred",
];
const MODIFIERS: &[&str] = &[
    "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth", "last", "next", "other", "same", "final",
    "nearest", "closest", "farthest", "furthest",
];
const PREPOSITIONS: &[&str] = &[
    "past", "through", "thru", "into", "in", "inside", "on", "onto", "at", "to", "toward", "towards", "from", "of", "by", "near", "beside",
    "besides", "between", "behind", "under", "underneath", "beneath", "over", "above", "below", "around", "round", "across", "along",
    "alongside", "up", "down", "out", "outside", "off", "via", "within", "without", "with", "against", "beyond", "opposite", "until", "till",
    "before", "after", "upon", "throughout", "among", "amongst", "like", "except", "for", "than", "as",
];
const CONJUNCTIONS: &[&str] = &["and", "or", "but", "nor", "then", "so", "yet", "once", "when", "while", "if", "unless", "because"];
const SUBJECTS: &[&str] = &["you", "i", "we", "they", "he", "she", "it"];
const PRONOUNS: &[&str] = &[
    "them", "him", "me", "us", "yourself", "itself", "there", "here", "which", "that", "who", "whom", "whose", "what", "where", "how",
    "whichever", "wherever", "whatever", "anything", "something", "everything", "nothing",
];
const AUXILIARIES: &[&str] = &[
    "is", "are", "was", "were", "be", "been", "being", "am", "will", "would", "should", "could", "can", "may", "might", "must", "shall", "do",
    "does", "did", "have", "has", "had", "let", "please", "need", "want", "try",
];
const ADVERBS: &[&str] = &[
    "straight", "forward", "forwards", "ahead", "back", "backward", "backwards", "again", "away", "further", "farther", "halfway", "upstairs",
    "downstairs", "not", "also", "just", "only", "very", "too", "even", "almost", "nearly", "approximately", "roughly", "twice",
    "now", "still", "soon", "already", "quite", "much", "more", "less", "most", "least", "far", "nearby", "close", "together",
    "immediately", "slightly", "directly", "okay", "ok",
];
const DIRECTIONS: &[&str] = &[
    "left", "right", "north", "south", "east", "west", "northeast", "northwest", "southeast", "southwest", "clockwise", "counterclockwise",
    "anticlockwise", "counter-clockwise", "left-hand", "right-hand", "lefthand", "righthand",
];
/// Motion and instruction verbs (lemmas); inflected forms are found by [`is_motion_verb`].
const VERBS: &[&str] = &[
    "walk", "go", "turn", "take", "make", "exit", "enter", "stop", "wait", "continue", "keep", "head", "proceed", "pass", "leave", "move",
    "climb", "descend", "ascend", "follow", "cross", "stand", "face", "veer", "bear", "reach", "find", "see", "look", "come", "get", "pause",
    "stay", "arrive", "travel", "approach", "navigate", "hang", "curve", "swing", "step", "start", "begin", "use", "locate", "notice", "lead",
    "run", "jog", "remain", "traverse", "circle", "loop", "return", "rotate", "spin", "pivot", "halt", "hug", "hit",
];
const IRREGULAR_VERBS: &[&str] = &[
    "went", "gone", "goes", "took", "taken", "made", "came", "saw", "seen", "found", "got", "gotten", "stood", "kept", "led", "ran", "began",
    "begun", "bore", "borne",
];
/// Pre-defined non-landmark words: a noun phrase whose head is one of these is dropped
/// ("the bottom of the stairs" keeps "stairs"; "the front door" keeps "front door").
const NON_LANDMARKS: &[&str] = &[
    "left", "right", "end", "way", "top", "bottom", "front", "side", "step", "meter", "metre", "foot", "feet", "inch", "yard", "pace",
    "degree", "turn", "direction", "middle", "center", "centre", "rest", "bit", "couple", "lot", "time", "half", "hand", "point",
];

fn has(list: &[&str], w: &str) -> bool {
    list.contains(&w)
}

/// Whether `w` is a form of one of the motion/instruction verbs (walks, walked, walking,
/// stopped, moving).
fn is_motion_verb(w: &str) -> bool {
    if has(VERBS, w) || has(IRREGULAR_VERBS, w) {
        return true;
    }
    if !w.is_ascii() {
        return false;
    }
    let base_forms = |stem: &str| -> bool {
        if stem.len() < 2 {
            return false;
        }
        let e = format!("{stem}e");
        // "stopp" -> "stop": a doubled final consonant.
        let b = stem.as_bytes();
        let undoubled = b.len() >= 3 && b[b.len() - 1] == b[b.len() - 2] && !b"aeiou".contains(&b[b.len() - 1]);
        has(VERBS, stem) || has(VERBS, &e) || (undoubled && has(VERBS, &stem[..stem.len() - 1]))
    };
    if let Some(stem) = w.strip_suffix("ing") {
        return base_forms(stem);
    }
    if let Some(stem) = w.strip_suffix("ed") {
        return base_forms(stem);
    }
    if let Some(stem) = w.strip_suffix("es") {
        if has(VERBS, stem) {
            return true;
        }
    }
    if let Some(stem) = w.strip_suffix('s') {
        return has(VERBS, stem);
    }
    false
}

#[derive(Debug, Clone)]
struct Token {
    word: String,
    class: Class,
}

/// Lowercased words and punctuation marks. Apostrophes and hyphens inside a word stay in it;
/// a possessive "'s" is dropped ("kitchen's" -> "kitchen").
fn tokenise(text: &str) -> Vec<Token> {
    let chars: Vec<char> = text.chars().map(|c| if c == '\u{2019}' || c == '\u{2018}' { '\'' } else { c }).collect();
    let mut out = Vec::new();
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut Vec<Token>| {
        if !word.is_empty() {
            let mut w = word.to_lowercase();
            let keep_s = ["it's", "that's", "there's", "let's", "what's", "here's", "he's", "she's", "where's"];
            if w.ends_with("'s") && !keep_s.contains(&w.as_str()) {
                w.truncate(w.len() - 2);
            }
            out.push(Token { word: w, class: Class::Content });
            word.clear();
        }
    };
    for (i, &c) in chars.iter().enumerate() {
        if c.is_alphanumeric() {
            word.push(c);
            continue;
        }
        let inner = (c == '\'' || c == '-') && !word.is_empty() && chars.get(i + 1).is_some_and(|n| n.is_alphanumeric());
        if inner {
            word.push(c);
            continue;
        }
        flush(&mut word, &mut out);
        match c {
            '.' | '!' | '?' | ';' | ':' => out.push(Token { word: c.to_string(), class: Class::Stop }),
            ',' | '(' | ')' | '"' | '-' | '\u{2013}' | '\u{2014}' | '\u{201c}' | '\u{201d}' | '\'' => out.push(Token { word: c.to_string(), class: Class::Comma }),
            _ => {}
        }
    }
    flush(&mut word, &mut out);
    out
}

/// The lexicon's class of a word, before context.
fn lexical_class(w: &str) -> Class {
    if w.chars().all(|c| c.is_ascii_digit()) {
        return Class::Num;
    }
    let ordinal_digits = w.is_ascii() && w.len() > 2 && w[..w.len() - 2].chars().all(|c| c.is_ascii_digit()) && ["st", "nd", "rd", "th"].iter().any(|s| w.ends_with(s));
    if ordinal_digits || has(MODIFIERS, w) {
        return Class::Mod;
    }
    if has(DETERMINERS, w) {
        Class::Det
    } else if has(NUMBERS, w) {
        Class::Num
    } else if has(PREPOSITIONS, w) {
        Class::Prep
    } else if has(CONJUNCTIONS, w) {
        Class::Conj
    } else if has(SUBJECTS, w) || (w.contains('\'') && w.chars().any(|c| c.is_alphabetic())) {
        // Contractions: you'll, it's, don't, can't.
        Class::Subj
    } else if has(PRONOUNS, w) {
        Class::Pron
    } else if has(AUXILIARIES, w) {
        Class::Aux
    } else if has(DIRECTIONS, w) {
        Class::Dir
    } else if has(ADVERBS, w) {
        Class::Adv
    } else if is_motion_verb(w) {
        Class::Verb
    } else {
        Class::Content
    }
}

/// Lexical classes, then left to right the contextual rules that tell verbs from nouns.
fn tag(text: &str) -> Vec<Token> {
    let mut toks = tokenise(text);
    for t in toks.iter_mut() {
        if t.class == Class::Content {
            t.class = lexical_class(&t.word);
        }
    }
    // "next to" is a preposition; "the next door" a modifier.
    for i in 0..toks.len() {
        if toks[i].word == "next" && toks.get(i + 1).is_some_and(|n| n.word == "to") {
            toks[i].class = Class::Prep;
        }
    }
    let in_np = |c: Class| matches!(c, Class::Det | Class::Num | Class::Mod | Class::Content);
    for i in 0..toks.len() {
        let prev = if i > 0 { Some(toks[i - 1].class) } else { None };
        let next = toks.get(i + 1).map(|t| t.class);
        let clause_start = prev.is_none() || matches!(prev, Some(Class::Stop | Class::Comma)) || (i > 0 && toks[i - 1].word == "then");
        let ends_clause = matches!(next, None | Some(Class::Stop | Class::Comma | Class::Conj));
        match toks[i].class {
            Class::Verb => {
                // "the exit", "a turn": a verb's form right after a determiner is a noun; so is
                // one closing a phrase begun by a determiner ("the tv stand.", "the bus stop and").
                let after_det = matches!(prev, Some(Class::Det | Class::Num | Class::Mod));
                let closes_np = prev == Some(Class::Content) && ends_clause && (0..i).rev().take_while(|&k| in_np(toks[k].class)).any(|k| toks[k].class == Class::Det);
                if after_det || closes_np {
                    toks[i].class = Class::Content;
                }
            }
            Class::Content => {
                let w = &toks[i].word;
                let starts_phrase = !matches!(prev, Some(Class::Det | Class::Num | Class::Mod | Class::Content));
                if matches!(prev, Some(Class::Subj | Class::Aux)) {
                    // "you reach", "will notice": a verb.
                    toks[i].class = Class::Verb;
                } else if starts_phrase && next == Some(Class::Det) {
                    // "Hug the wall": an open word that takes a determiner phrase is a verb.
                    toks[i].class = Class::Verb;
                } else if clause_start && matches!(next, Some(Class::Prep | Class::Dir | Class::Adv)) {
                    // "Veer left", "Head towards": a clause-initial imperative.
                    toks[i].class = Class::Verb;
                } else if starts_phrase && w.len() >= 5 && w.ends_with("ly") {
                    // "slowly", "carefully" (but "the family room").
                    toks[i].class = Class::Adv;
                }
            }
            _ => {}
        }
    }
    toks
}

/// The ordered landmark noun phrases of an English instruction: base noun phrases (runs of
/// modifiers and open words, determiners and numbers left out), dropping a phrase whose head
/// is a pre-defined non-landmark word or that has no head noun, and dropping a phrase equal
/// (after [`normalise`]) to the one before it.
pub fn rules_extract(text: &str) -> Vec<String> {
    let toks = tag(text);
    let mut phrases: Vec<Vec<&Token>> = Vec::new();
    let mut cur: Vec<&Token> = Vec::new();
    for t in &toks {
        if matches!(t.class, Class::Content | Class::Mod) {
            cur.push(t);
        } else if !cur.is_empty() {
            phrases.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        phrases.push(cur);
    }
    let mut out: Vec<String> = Vec::new();
    for p in phrases {
        let Some(head) = p.last() else { continue };
        if head.class == Class::Mod {
            continue;
        }
        let head_word = head.word.rsplit('-').next().unwrap_or(&head.word);
        if has(NON_LANDMARKS, &depluralise(head_word)) || has(NON_LANDMARKS, head_word) {
            continue;
        }
        let phrase = p.iter().map(|t| t.word.as_str()).collect::<Vec<_>>().join(" ");
        if out.last().is_some_and(|l| normalise(l) == normalise(&phrase)) {
            continue;
        }
        out.push(phrase);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// ESR.

/// "stairs" -> "stair", "couches" -> "couch", "bodies" -> "body"; "glass", "bus" stay. Simple
/// suffix rules, no dictionary ("shelves" -> "shelve").
pub fn depluralise(w: &str) -> String {
    let n = w.chars().count();
    if n <= 3 || !w.ends_with('s') {
        return w.to_string();
    }
    if n > 4 && w.ends_with("ies") {
        return format!("{}y", &w[..w.len() - 3]);
    }
    if ["sses", "shes", "ches", "xes", "zzes"].iter().any(|s| w.ends_with(s)) {
        return w[..w.len() - 2].to_string();
    }
    if ["ss", "us", "is"].iter().any(|s| w.ends_with(s)) {
        return w.to_string();
    }
    w[..w.len() - 1].to_string()
}

/// The form two landmarks are compared in: lowercase, punctuation and hyphens as spaces, the
/// articles a/an/the removed, every word depluralised ("The Kitchen-Chairs" = "kitchen chair").
pub fn normalise(name: &str) -> String {
    let lower = name.to_lowercase();
    let spaced: String = lower.chars().map(|c| if c.is_alphanumeric() || c == '\'' { c } else { ' ' }).collect();
    spaced.split_whitespace().filter(|w| !matches!(*w, "a" | "an" | "the")).map(depluralise).collect::<Vec<_>>().join(" ")
}

/// Length of the longest common subsequence of two sequences.
pub fn lcs_len<T: PartialEq>(a: &[T], b: &[T]) -> usize {
    let mut row = vec![0usize; b.len() + 1];
    for x in a {
        let mut diag = 0;
        for (j, y) in b.iter().enumerate() {
            let up = row[j + 1];
            row[j + 1] = if x == y { diag + 1 } else { up.max(row[j]) };
            diag = up;
        }
    }
    row[b.len()]
}

fn lcs_normalised<S: AsRef<str>, T: AsRef<str>>(extracted: &[S], truth: &[T]) -> usize {
    let a: Vec<String> = extracted.iter().map(|s| normalise(s.as_ref())).collect();
    let b: Vec<String> = truth.iter().map(|s| normalise(s.as_ref())).collect();
    lcs_len(&a, &b)
}

/// Extraction Success Rate of one instruction: |LCS(L, L^)| / max(|L|, |L^|) over normalised
/// landmarks; 1 when both lists are empty.
pub fn esr<S: AsRef<str>, T: AsRef<str>>(extracted: &[S], truth: &[T]) -> f64 {
    let d = extracted.len().max(truth.len());
    if d == 0 {
        return 1.0;
    }
    lcs_normalised(extracted, truth) as f64 / d as f64
}

/// The recall-only variant |LCS(L, L^)| / |L^| (extra landmarks cost nothing); 1 when the
/// ground truth is empty.
pub fn esr_recall<S: AsRef<str>, T: AsRef<str>>(extracted: &[S], truth: &[T]) -> f64 {
    if truth.is_empty() {
        return 1.0;
    }
    lcs_normalised(extracted, truth) as f64 / truth.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn lcs_of_known_lists() {
        assert_eq!(lcs_len::<u8>(&[], &[]), 0);
        assert_eq!(lcs_len(&[1, 2, 3], &[] as &[i32]), 0);
        assert_eq!(lcs_len(&[1, 2, 3], &[1, 2, 3]), 3);
        assert_eq!(lcs_len(&[1, 3], &[1, 2, 3]), 2);
        assert_eq!(lcs_len(&[3, 2, 1], &[1, 2, 3]), 1);
        // ABCBDAB / BDCABA: 4 (BCBA), the textbook case.
        assert_eq!(lcs_len(b"ABCBDAB", b"BDCABA"), 4);
        assert_eq!(lcs_len(b"XMJYAUZ", b"MZJAWXU"), 4);
    }

    #[test]
    fn esr_of_exact_missing_extra_and_reordered_lists() {
        let truth = s(&["stairs", "fireplace", "kitchen desk"]);
        assert_eq!(esr(&truth, &truth), 1.0);
        assert_eq!(esr_recall(&truth, &truth), 1.0);
        // One missed: 2 / 3 both ways.
        let missing = s(&["stairs", "kitchen desk"]);
        assert!((esr(&missing, &truth) - 2.0 / 3.0).abs() < 1e-12);
        assert!((esr_recall(&missing, &truth) - 2.0 / 3.0).abs() < 1e-12);
        // One extra: ESR 3 / 4, recall unaffected.
        let extra = s(&["stairs", "hallway", "fireplace", "kitchen desk"]);
        assert!((esr(&extra, &truth) - 0.75).abs() < 1e-12);
        assert_eq!(esr_recall(&extra, &truth), 1.0);
        // Reversed: only one in order.
        let reversed = s(&["kitchen desk", "fireplace", "stairs"]);
        assert!((esr(&reversed, &truth) - 1.0 / 3.0).abs() < 1e-12);
        // Two swapped: 2 / 3.
        let swapped = s(&["fireplace", "stairs", "kitchen desk"]);
        assert!((esr(&swapped, &truth) - 2.0 / 3.0).abs() < 1e-12);
        // Nothing extracted, nothing to extract.
        assert_eq!(esr::<String, String>(&[], &truth), 0.0);
        assert_eq!(esr::<String, String>(&[], &[]), 1.0);
        assert_eq!(esr_recall::<String, String>(&truth, &[]), 1.0);
    }

    #[test]
    fn landmarks_match_after_normalising() {
        assert_eq!(normalise("The Stairs"), "stair");
        assert_eq!(normalise("a kitchen-chairs"), "kitchen chair");
        assert_eq!(normalise("couches"), "couch");
        assert_eq!(normalise("glass"), "glass");
        assert_eq!(normalise("bodies"), "body");
        assert_eq!(esr(&s(&["the staircase", "Fireplaces"]), &s(&["staircase", "fireplace"])), 1.0);
        // Different words stay different.
        assert_eq!(esr(&s(&["stairs"]), &s(&["staircase"])), 0.0);
    }

    #[test]
    fn the_papers_prompt_example() {
        // The example of SMART's prompt (Sec. 3.3.1), with and without articles.
        assert_eq!(rules_extract("Walk past bottom of stairs. Walk past fireplace. Wait at kitchen desk."), s(&["stairs", "fireplace", "kitchen desk"]));
        assert_eq!(
            rules_extract("Walk past the bottom of the stairs. Walk past the fireplace. Wait at the kitchen desk."),
            s(&["stairs", "fireplace", "kitchen desk"])
        );
    }

    #[test]
    fn r2r_style_instructions() {
        let cases: &[(&str, &[&str])] = &[
            (
                "Turn left at the top of the stairs and walk down the hallway to the second door on the right.",
                &["stairs", "hallway", "second door"],
            ),
            ("Exit the bedroom and go straight into the bathroom. Stop in front of the sink.", &["bedroom", "bathroom", "sink"]),
            ("Go up the stairs and stop once you reach the landing.", &["stairs", "landing"]),
            ("Head towards the kitchen and wait next to the refrigerator.", &["kitchen", "refrigerator"]),
            ("Hug the wall on your left until you get to the front door, then take two steps forward and stop.", &["wall", "front door"]),
            (
                "Walk out of the living room, make a right turn and walk past the dining table and chairs. Wait by the tv stand.",
                &["living room", "dining table", "chairs", "tv stand"],
            ),
            ("Veer right around the couch and enter the family room. Stop at the end of the rug.", &["couch", "family room", "rug"]),
            ("walk straight past the couch turn left and stop at the waiting room's door", &["couch", "waiting room door"]),
        ];
        for (text, want) in cases {
            assert_eq!(rules_extract(text), s(want), "{text}");
        }
    }

    #[test]
    fn limits_of_the_rules() {
        // A verb-shaped compound head before a preposition reads as a verb: "stand" is lost.
        assert_eq!(rules_extract("Stop next to the tv stand in the corner."), s(&["tv", "corner"]));
        // Consecutive repeats are one landmark; repeats further apart stay.
        assert_eq!(rules_extract("Leave the bedroom for the bedroom, then enter the hall and the bedroom."), s(&["bedroom", "hall", "bedroom"]));
        assert!(rules_extract("Turn left. Go forward two meters and stop.").is_empty());
        // Other scripts do not panic (extract() refuses them before this; see below).
        let _ = rules_extract("सोफे को पार करें, 2nd, ’s’, ६ठा");
    }

    fn episode(text: &str, language: &str, landmarks: &[&str]) -> Episode {
        use crate::format::episodes::{EpisodeInfo, Instruction, Landmark};
        Episode {
            episode_id: "e1".into(),
            trajectory_id: "t1".into(),
            scene_id: "s".into(),
            start_position: Default::default(),
            start_rotation: [0.0, 0.0, 0.0, 1.0],
            goals: vec![],
            reference_path: vec![],
            locations: vec![],
            info: EpisodeInfo { geodesic_distance: 1.0 },
            instruction: Instruction { instruction_text: text.into(), instruction_id: "i1".into(), language: language.into(), ..Default::default() },
            landmarks: landmarks.iter().map(|n| Landmark { name: n.to_string(), co_occurring: vec![] }).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn sources_and_languages() {
        assert_eq!("rules".parse::<LandmarkSource>(), Ok(LandmarkSource::Rules));
        assert_eq!("annotations".parse::<LandmarkSource>(), Ok(LandmarkSource::Annotations));
        let err = "gpt3".parse::<LandmarkSource>().unwrap_err();
        assert!(err.to_string().contains("`gpt3`"), "{err}");
        for s in LandmarkSource::ALL {
            assert_eq!(s.to_string().parse::<LandmarkSource>(), Ok(s));
        }

        let en = episode("Walk past the sofa and stop at the bed.", "en-US", &["sofa", "bed"]);
        assert_eq!(extract(&en, LandmarkSource::Annotations).unwrap(), s(&["sofa", "bed"]));
        assert_eq!(extract(&en, LandmarkSource::Rules).unwrap(), s(&["sofa", "bed"]));
        // Hindi is not covered by the rules: an error, never an empty list.
        let hi = episode("सोफे को पार करें और बिस्तर के पास रुकें।", "hi-IN", &["sofa", "bed"]);
        assert!(matches!(extract(&hi, LandmarkSource::Rules), Err(LandmarkError::Language { ref language, .. }) if language == "hi-IN"));
        assert_eq!(extract(&hi, LandmarkSource::Annotations).unwrap(), s(&["sofa", "bed"]));
        let te = episode("...", "te-IN", &[]);
        assert!(matches!(extract(&te, LandmarkSource::Rules), Err(LandmarkError::Language { .. })));
        assert!(matches!(extract(&te, LandmarkSource::Annotations), Err(LandmarkError::NoAnnotations { .. })));
        assert!(is_english("en") && is_english("en-IN") && !is_english("hi-IN"));
    }
}
