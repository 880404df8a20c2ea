//! The payload docs are the layout: a foreign client builds its structs and opens its services
//! from `docs/payloads.md` alone, so every number there must be the one the processes use. The
//! layout is rebuilt from the documented C types as ctypes would, and compared with the Rust
//! types, their source docs ("Offset 8, `u64`.") and the live iceoryx2 services.

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::mem::{align_of, offset_of, size_of};

use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use coi_protocol::payload::{
    Action, FRAME_BYTES, Frame, GOAL_MAX_DIM, Goal, INSTRUCTION_MAX_BYTES, Imagination,
    Instruction, OracleFrame, SEMANTIC_SIZE, STATUS_MESSAGE_BYTES, Status, Tick, WorldState,
};
use coi_protocol::{Deployment, Role, Topic};

const DOC: &str = include_str!("../../docs/payloads.md");

/// Outside observers every service must have room for, beyond the deployment's subscribers
/// and one restarted process overlapping its dead predecessor.
const OBSERVERS: usize = 2;

/// One field as the Rust type has it.
#[derive(Debug)]
struct LiveField {
    name: &'static str,
    offset: usize,
    size: usize,
}

/// A payload as compiled, with its topic constants and source file.
#[derive(Debug)]
struct Live {
    name: &'static str,
    source: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<LiveField>,
    service: &'static str,
    history: usize,
    max_buffer: usize,
    max_publishers: usize,
    max_subscribers: usize,
    wakes: bool,
}

fn field_size<T, F>(_: impl Fn(&T) -> &F) -> usize {
    size_of::<F>()
}

/// Every field must be named here; the test also checks this list against the source, so a
/// field added to the struct but not here (or to the docs) fails.
macro_rules! live {
    ($ty:ident, $file:literal, [$($field:ident),* $(,)?]) => {
        Live {
            name: stringify!($ty),
            source: include_str!(concat!("../src/payload/", $file)),
            // SAFETY: only reads the name the derive attached; nothing is sent.
            type_name: unsafe { <$ty as ZeroCopySend>::type_name() },
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields: vec![$(LiveField {
                name: stringify!($field),
                offset: offset_of!($ty, $field),
                size: field_size(|v: &$ty| &v.$field),
            }),*],
            service: <$ty as Topic>::SERVICE,
            history: <$ty as Topic>::HISTORY,
            max_buffer: <$ty as Topic>::MAX_BUFFER,
            max_publishers: <$ty as Topic>::MAX_PUBLISHERS,
            max_subscribers: <$ty as Topic>::MAX_SUBSCRIBERS,
            wakes: <$ty as Topic>::WAKES,
        }
    };
}

fn payloads() -> Vec<Live> {
    vec![
        live! { Action, "action.rs", [
            episode, step, goal_seq, goal_step, decide_ns, action, source, flags, reserved,
        ] },
        live! { Frame, "frame.rs", [
            episode, step, seed, rendered_ns, sent_ns, flags, instruction_id, pixels,
        ] },
        live! { Goal, "goal.rs", [
            seq, source_episode, source_step, published_ns, instruction_id, producer, dim,
            reserved, embedding,
        ] },
        live! { Imagination, "imagination.rs", [
            seq, source_episode, source_step, started_ns, finished_ns, instruction_id, producer,
            pixels,
        ] },
        live! { Instruction, "instruction.rs", [id, len, published_ns, text] },
        live! { OracleFrame, "oracle.rs", [
            source_episode, source_step, steps, instruction_id, reserved, pixels,
        ] },
        live! { Status, "status.rs", [
            sent_ns, episode, step, frames, outputs, missed_deadlines, refused, process, state, pid,
            message_kind, message_len, reserved, message,
        ] },
        live! { Tick, "tick.rs", [episode, step] },
        live! { WorldState, "world_state.rs", [
            episode, step, player_x, player_y, world_width, world_height, daylight, facing_x,
            facing_y, sleeping, dead, inventory, achievements, semantic,
        ] },
    ]
}

/// A field row of `docs/payloads.md`.
#[derive(Debug)]
struct DocField {
    name: String,
    c_type: String,
    offset: usize,
    size: usize,
}

/// A payload section of `docs/payloads.md`: its key/value table and its field table.
#[derive(Debug, Default)]
struct DocPayload {
    keys: BTreeMap<String, String>,
    fields: Vec<DocField>,
}

impl DocPayload {
    fn key(&self, payload: &str, key: &str) -> &str {
        self.keys
            .get(key)
            .unwrap_or_else(|| panic!("docs/payloads.md: {payload} has no `{key}` row"))
    }

    fn number(&self, payload: &str, key: &str) -> usize {
        let value = self.key(payload, key);
        value
            .parse()
            .unwrap_or_else(|_| panic!("docs/payloads.md: {payload} {key} {value:?} is no number"))
    }
}

fn cells(line: &str) -> Vec<&str> {
    let inner = line.trim().trim_start_matches('|').trim_end_matches('|');
    inner
        .split('|')
        .map(|c| c.trim().trim_matches('`'))
        .collect()
}

/// Sections headed "## `Name`", each with "| key | value |" and "| field | C type | offset |
/// size | meaning |" tables.
fn parse_doc(doc: &str) -> BTreeMap<String, DocPayload> {
    let mut payloads = BTreeMap::new();
    let mut current: Option<String> = None;
    let mut table = "";
    for (i, line) in doc.lines().enumerate() {
        let at = || format!("docs/payloads.md:{}", i + 1);
        if let Some(heading) = line.strip_prefix("## ") {
            current = heading
                .strip_prefix('`')
                .and_then(|h| h.strip_suffix('`'))
                .map(str::to_string);
            if let Some(name) = &current {
                assert!(
                    payloads
                        .insert(name.clone(), DocPayload::default())
                        .is_none(),
                    "{}: {name} twice",
                    at()
                );
            }
            table = "";
            continue;
        }
        let Some(name) = &current else { continue };
        if !line.starts_with('|') {
            table = "";
            continue;
        }
        let row = cells(line);
        if row[0].starts_with("---") {
            continue;
        }
        let entry = payloads.get_mut(name).expect("section");
        match (table, row[0]) {
            ("", "key") => table = "key",
            ("", "field") => {
                assert_eq!(
                    row,
                    ["field", "C type", "offset", "size", "meaning"],
                    "{}",
                    at()
                );
                table = "field";
            }
            ("", other) => panic!("{}: unknown table {other:?}", at()),
            ("key", key) => {
                assert_eq!(row.len(), 2, "{}: a key row has 2 cells", at());
                entry.keys.insert(key.to_string(), row[1].to_string());
            }
            (_, field) => {
                assert_eq!(row.len(), 5, "{}: a field row has 5 cells", at());
                let number = |cell: &str| {
                    cell.parse()
                        .unwrap_or_else(|_| panic!("{}: {cell:?} is no number", at()))
                };
                entry.fields.push(DocField {
                    name: field.to_string(),
                    c_type: row[1].to_string(),
                    offset: number(row[2]),
                    size: number(row[3]),
                });
            }
        }
    }
    payloads
}

/// Size (= alignment) of a C scalar as ctypes has it on this platform.
fn c_scalar(name: &str) -> usize {
    match name {
        "uint8_t" | "int8_t" => 1,
        "uint32_t" | "int32_t" | "float" => 4,
        "uint64_t" => 8,
        other => panic!("docs/payloads.md: unknown C type {other:?}"),
    }
}

/// `uint8_t[16]` → ("uint8_t", 16); a scalar has count 1.
fn c_type(text: &str) -> (&str, usize) {
    match text.split_once('[') {
        Some((elem, rest)) => {
            let count = rest
                .strip_suffix(']')
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("docs/payloads.md: bad array type {text:?}"));
            (elem, count)
        }
        None => (text, 1),
    }
}

/// The C layout of documented fields alone: (offset of each, size, alignment), as a
/// `ctypes.Structure` with these `_fields_` would lay them out.
fn c_layout(fields: &[DocField]) -> (Vec<usize>, usize, usize) {
    let (mut end, mut align) = (0usize, 1);
    let mut offsets = Vec::new();
    for field in fields {
        let (elem, count) = c_type(&field.c_type);
        let a = c_scalar(elem);
        let offset = end.next_multiple_of(a);
        offsets.push(offset);
        end = offset + a * count;
        align = align.max(a);
    }
    (offsets, end.next_multiple_of(align), align)
}

/// The C type a Rust field type in a doc comment stands for: `u64` → `uint64_t`,
/// `[u8; 16]` → `uint8_t[16]`.
fn rust_to_c(rust: &str) -> String {
    let scalar = |t: &str| {
        match t {
            "u8" => "uint8_t",
            "i8" => "int8_t",
            "u32" => "uint32_t",
            "i32" => "int32_t",
            "f32" => "float",
            "u64" => "uint64_t",
            other => panic!("unknown Rust field type {other:?}"),
        }
        .to_string()
    };
    match rust.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        Some(array) => {
            let (elem, count) = array
                .split_once("; ")
                .unwrap_or_else(|| panic!("bad array type {rust:?}"));
            format!("{}[{}]", scalar(elem), eval_len(count))
        }
        None => scalar(rust),
    }
}

/// An array length as written in the source: numbers and the crate's constants, multiplied.
fn eval_len(expr: &str) -> usize {
    expr.split('*')
        .map(|term| match term.trim() {
            "FRAME_BYTES" => FRAME_BYTES,
            "GOAL_MAX_DIM" => GOAL_MAX_DIM,
            "INSTRUCTION_MAX_BYTES" => INSTRUCTION_MAX_BYTES,
            "STATUS_MESSAGE_BYTES" => STATUS_MESSAGE_BYTES,
            "SEMANTIC_SIZE" => SEMANTIC_SIZE,
            n => n
                .parse()
                .unwrap_or_else(|_| panic!("array length {n:?}: add the constant to eval_len")),
        })
        .product()
}

/// A field as its source declares and documents it.
#[derive(Debug)]
struct SourceField {
    name: String,
    /// Declared type, lengths evaluated, as a C type.
    declared: String,
    /// "Offset N, `type`." from the first line of its doc comment.
    doc_offset: usize,
    /// The type named there, as a C type.
    doc_type: String,
}

/// The struct's "Size N bytes, alignment A." and its fields, from the source file.
fn parse_source(live: &Live) -> ((usize, usize), Vec<SourceField>) {
    let lines: Vec<&str> = live.source.lines().collect();
    let head = format!("pub struct {} {{", live.name);
    let start = lines
        .iter()
        .position(|l| *l == head)
        .unwrap_or_else(|| panic!("{}: no `{head}` in its source", live.name));
    let size_line = lines[..start]
        .iter()
        .rev()
        .take_while(|l| l.starts_with("///") || l.starts_with("#["))
        .find_map(|l| l.strip_prefix("/// Size "))
        .unwrap_or_else(|| panic!("{}: no \"Size N bytes\" in its doc comment", live.name));
    let (size, align) = size_line
        .strip_suffix('.')
        .and_then(|s| s.split_once(" bytes, alignment "))
        .map(|(s, a)| (s.replace(',', ""), a.to_string()))
        .and_then(|(s, a)| Some((s.parse().ok()?, a.parse().ok()?)))
        .unwrap_or_else(|| panic!("{}: bad size line {size_line:?}", live.name));

    let mut fields = Vec::new();
    let mut first_doc: Option<&str> = None;
    for line in lines[start + 1..].iter().map(|l| l.trim()) {
        if line == "}" {
            break;
        }
        if let Some(doc) = line.strip_prefix("///") {
            first_doc.get_or_insert(doc.trim());
            continue;
        }
        let Some((name, ty)) = line
            .strip_prefix("pub ")
            .and_then(|l| l.strip_suffix(','))
            .and_then(|l| l.split_once(": "))
        else {
            panic!("{}: unexpected line in the struct: {line:?}", live.name);
        };
        let doc = first_doc
            .take()
            .unwrap_or_else(|| panic!("{}::{name} has no doc comment", live.name));
        let (offset, doc_type) = doc
            .strip_prefix("Offset ")
            .and_then(|d| d.split_once(", `"))
            .and_then(|(o, rest)| Some((o.parse().ok()?, rest.split_once("`.")?.0)))
            .unwrap_or_else(|| {
                panic!(
                    "{}::{name}: its doc must start with \"Offset N, `type`.\", not {doc:?}",
                    live.name
                )
            });
        fields.push(SourceField {
            name: name.to_string(),
            declared: rust_to_c(ty),
            doc_offset: offset,
            doc_type: rust_to_c(doc_type),
        });
    }
    ((size, align), fields)
}

#[test]
fn every_payload_is_documented_and_nothing_else() {
    let doc = parse_doc(DOC);
    let live: Vec<&str> = payloads().iter().map(|p| p.name).collect();
    let documented: Vec<&str> = doc.keys().map(String::as_str).collect();
    let mut sorted = live.clone();
    sorted.sort_unstable();
    assert_eq!(documented, sorted, "payload sections of docs/payloads.md");
}

#[test]
fn the_documented_layout_is_the_live_layout() {
    let doc = parse_doc(DOC);
    for live in payloads() {
        let name = live.name;
        let entry = doc
            .get(name)
            .unwrap_or_else(|| panic!("docs/payloads.md has no section for {name}"));
        let live_names: Vec<&str> = live.fields.iter().map(|f| f.name).collect();
        assert_eq!(
            entry
                .fields
                .iter()
                .map(|f| f.name.as_str())
                .collect::<Vec<_>>(),
            live_names,
            "{name}: the fields of docs/payloads.md, in order"
        );

        // As ctypes would build it from the documented types alone.
        let (offsets, size, align) = c_layout(&entry.fields);
        assert_eq!(
            size, live.size,
            "{name}: size built from the documented fields"
        );
        assert_eq!(
            align, live.align,
            "{name}: alignment built from the documented fields"
        );
        assert_eq!(
            entry.number(name, "size"),
            live.size,
            "{name}: documented size"
        );
        assert_eq!(
            entry.number(name, "alignment"),
            live.align,
            "{name}: documented alignment"
        );
        for ((field, offset), real) in entry.fields.iter().zip(offsets).zip(&live.fields) {
            let (elem, count) = c_type(&field.c_type);
            let at = format!("{name}::{}", field.name);
            assert_eq!(
                offset, real.offset,
                "{at}: offset built from the documented types"
            );
            assert_eq!(field.offset, real.offset, "{at}: documented offset");
            assert_eq!(
                c_scalar(elem) * count,
                real.size,
                "{at}: size of its C type"
            );
            assert_eq!(field.size, real.size, "{at}: documented size");
        }
        // The docs promise contiguous fields, so no byte of a payload is undocumented.
        let covered: usize = live.fields.iter().map(|f| f.size).sum();
        assert_eq!(covered, live.size, "{name} has implicit padding");

        // The source: every field documented, at its offset, with its declared type, which is
        // the C type of docs/payloads.md.
        let ((src_size, src_align), fields) = parse_source(&live);
        assert_eq!(src_size, live.size, "{name}: size in its doc comment");
        assert_eq!(
            src_align, live.align,
            "{name}: alignment in its doc comment"
        );
        assert_eq!(
            fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(),
            live_names,
            "{name}: the fields of its source, in order (add new ones to `payloads()`)"
        );
        for ((src, real), documented) in fields.iter().zip(&live.fields).zip(&entry.fields) {
            let at = format!("{name}::{}", src.name);
            assert_eq!(
                src.doc_offset, real.offset,
                "{at}: offset in its doc comment"
            );
            assert_eq!(src.doc_type, src.declared, "{at}: type in its doc comment");
            assert_eq!(
                documented.c_type, src.declared,
                "{at}: C type in docs/payloads.md"
            );
        }
    }
}

#[test]
fn the_documented_services_are_the_topics() {
    let doc = parse_doc(DOC);
    for live in payloads() {
        let name = live.name;
        let entry = &doc[name];
        assert_eq!(
            entry.key(name, "type_name"),
            live.type_name,
            "{name}: type_name"
        );
        assert_eq!(
            entry.key(name, "service"),
            format!("coi/{}", live.service),
            "{name}: service name as opened"
        );
        for (key, value) in [
            ("history", live.history),
            ("max buffer", live.max_buffer),
            ("max publishers", live.max_publishers),
            ("max subscribers", live.max_subscribers),
        ] {
            assert_eq!(entry.number(name, key), value, "{name}: {key}");
        }
        let wakes = if live.wakes { "yes" } else { "no" };
        assert_eq!(
            entry.key(name, "wakes receivers"),
            wakes,
            "{name}: wakes receivers"
        );
        let subscribers = entry.key(name, "subscribers").split(',').count();
        assert!(
            subscribers + 1 + OBSERVERS <= live.max_subscribers,
            "{name}: {subscribers} subscribers, a restart overlap and {OBSERVERS} observers \
             need more than {} slots",
            live.max_subscribers
        );
    }
}

/// Opens `T`'s services the way every process does; they live as long as the sender.
fn open<T: Topic>(deployment: &Deployment, node: &Node<ipc::Service>) -> Box<dyn Debug> {
    Box::new(deployment.sender::<T>(node).expect("sender"))
}

#[test]
fn the_live_services_are_the_documented_ones() {
    let doc = parse_doc(DOC);
    let deployment = Deployment::new(&format!("t{}-layout", std::process::id())).expect("name");
    {
        let node = deployment.node(Role::Probe).expect("node");
        let _senders = [
            open::<Action>(&deployment, &node),
            open::<Frame>(&deployment, &node),
            open::<Goal>(&deployment, &node),
            open::<Imagination>(&deployment, &node),
            open::<Instruction>(&deployment, &node),
            open::<OracleFrame>(&deployment, &node),
            open::<Status>(&deployment, &node),
            open::<Tick>(&deployment, &node),
            open::<WorldState>(&deployment, &node),
        ];

        let mut pubsub = BTreeMap::new();
        let mut events = BTreeMap::new();
        ipc::Service::list(deployment.config(), |service| {
            let config = service.static_details;
            let name = config.name().as_str().to_string();
            match config.messaging_pattern() {
                MessagingPattern::PublishSubscribe(p) => {
                    let types = p.message_type_details();
                    let (payload, header) = (&types.payload, &types.user_header);
                    let settings = [
                        p.history_size(),
                        p.subscriber_max_buffer_size(),
                        p.max_publishers(),
                        p.max_subscribers(),
                    ];
                    let payload = (
                        payload.type_name().to_string(),
                        payload.size(),
                        payload.alignment(),
                    );
                    let header = (
                        header.type_name().to_string(),
                        header.size(),
                        header.alignment(),
                    );
                    pubsub.insert(name, (payload, header, settings));
                }
                MessagingPattern::Event(e) => {
                    events.insert(name, [e.max_notifiers(), e.max_listeners()]);
                }
                _ => {}
            }
            CallbackProgression::Continue
        })
        .expect("list services");

        assert_eq!(pubsub.len(), doc.len(), "{pubsub:#?}");
        for (name, entry) in &doc {
            let service = entry.key(name, "service");
            let (payload, header, settings) = pubsub
                .get(service)
                .unwrap_or_else(|| panic!("{name}: no live service {service:?}: {pubsub:#?}"));
            let documented = (
                entry.key(name, "type_name").to_string(),
                entry.number(name, "size"),
                entry.number(name, "alignment"),
            );
            assert_eq!(*payload, documented, "{service}: payload type");
            assert_eq!(
                *header,
                ("()".to_string(), 0, 1),
                "{service}: no user header"
            );
            let keys = ["history", "max buffer", "max publishers", "max subscribers"];
            assert_eq!(
                *settings,
                keys.map(|k| entry.number(name, k)),
                "{service}: {keys:?}"
            );
            assert_eq!(
                events.get(service),
                Some(&[
                    entry.number(name, "max publishers"),
                    entry.number(name, "max subscribers")
                ]),
                "{service}: the paired event service (notifiers, listeners)"
            );
        }
    }
    assert!(deployment.release().expect("release"));
    assert_eq!(
        deployment.leftover_files(),
        Vec::<std::path::PathBuf>::new()
    );
}
