use super::*;
use crate::gate::Verdict;
use crate::law::{Energy, Port};
use crate::node::{Telemetry, UsedDelays};
use proptest::prelude::*;

fn float() -> impl Strategy<Value = f64> {
    prop_oneof![any::<f64>(), -1e3..1e3f64, Just(f64::NAN), Just(-0.0), Just(f64::INFINITY), Just(1e-9)]
}

fn floats(n: usize) -> impl Strategy<Value = Vec<String>> {
    prop::collection::vec(float().prop_map(|v| v.to_string()), n)
}

/// The cells of one line, as the hand-written formatter joined them: every number in
/// `Display` form. Reads back to a row that writes the same line, and a row written
/// and read again is the same row.
fn round_trip<R: Record + PartialEq + std::fmt::Debug>(cells: &[String]) -> Result<(), TestCaseError> {
    prop_assert_eq!(cells.len(), R::columns().len());
    let line = cells.join(",");
    let rows = R::read_rows(&format!("{line}\n"), 2).map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(rows.len(), 1);
    prop_assert_eq!(&rows[0].line(), &line);
    same_fields(&rows[0].line(), &csv_crate_line(&rows[0]))?;
    let file = format!("{}\n{}\n", R::columns().join(","), rows[0].line());
    let again = R::read(&file).map_err(|e| TestCaseError::fail(e.to_string()))?;
    if !line.contains("NaN") {
        prop_assert_eq!(&again[0], &rows[0]);
    }
    Ok(())
}

/// `ours` and the csv crate's line `theirs` hold the same fields: the same text, or for
/// a number the same value (the csv crate writes Ryu's form, `1e-9` and `1.0`, where the
/// files have `Display`'s, `0.000000001` and `1`: the cells above check that form).
fn same_fields(ours: &str, theirs: &str) -> Result<(), TestCaseError> {
    let fields = |line: &str| {
        let mut r = csv::ReaderBuilder::new().has_headers(false).from_reader(line.as_bytes());
        r.records().next().map(|r| r.unwrap().iter().map(str::to_string).collect::<Vec<_>>()).unwrap_or_default()
    };
    let (a, b) = (fields(ours), fields(theirs));
    prop_assert_eq!(a.len(), b.len(), "{} against {}", ours, theirs);
    for (x, y) in a.iter().zip(&b) {
        let same = x == y
            || matches!((x.parse::<f64>(), y.parse::<f64>()), (Ok(p), Ok(q)) if p.to_bits() == q.to_bits() || (p.is_nan() && q.is_nan()));
        prop_assert!(same, "field {} against {} in {} / {}", x, y, ours, theirs);
    }
    // Quoting: a field the csv crate quotes is quoted alike.
    prop_assert_eq!(ours.matches('"').count(), theirs.matches('"').count());
    Ok(())
}

/// The line the csv crate writes for `row`: the reference for [`line::append`].
fn csv_crate_line<R: Record>(row: &R) -> String {
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(Vec::new());
    w.serialize(row).unwrap();
    let mut bytes = w.into_inner().unwrap();
    bytes.pop();
    String::from_utf8(bytes).unwrap()
}

fn flag() -> impl Strategy<Value = String> {
    prop_oneof![Just("0".to_string()), Just("1".to_string())]
}

fn side_cells() -> impl Strategy<Value = Vec<String>> {
    (floats(15), flag(), any::<u32>(), floats(3), flag(), floats(5)).prop_map(|(mut a, safe, epoch, b, fault, c)| {
        a.push(safe);
        a.push(epoch.to_string());
        a.extend(b);
        a.push(fault);
        a.extend(c);
        a.push(epoch.to_string());
        a
    })
}

fn inbox_cells() -> impl Strategy<Value = Vec<String>> {
    let head = (any::<i64>(), any::<i64>(), "[a-z, \"]{1,8}", any::<u64>(), any::<i64>(), floats(3), any::<i64>());
    let sync = (any::<u32>(), flag(), flag(), any::<u32>(), any::<i64>(), floats(6));
    let tail = (prop::sample::select(Verdict::ALL.to_vec()), any::<i64>());
    (head, sync, tail).prop_map(
        |((step, recv, kind, seq, stamp, xvf, din), (ep, sa, co, pr, re, z), (verdict, err))| {
            let kind = if kind.contains([',', '"']) { format!("\"{}\"", kind.replace('"', "\"\"")) } else { kind };
            let mut c = vec![step.to_string(), recv.to_string(), kind, seq.to_string(), stamp.to_string()];
            c.extend(xvf);
            c.extend([din.to_string(), ep.to_string(), sa, co, pr.to_string(), re.to_string()]);
            c.extend(z);
            c.extend([verdict.name().to_string(), err.to_string(), (err as u32).to_string()]);
            c
        },
    )
}

proptest! {
    #[test]
    fn a_simulation_trace_row_round_trips_in_the_hand_written_format(
        scheme in "[a-z-]{1,14}", values in floats(42)
    ) {
        let mut cells = vec![scheme];
        cells.extend(values);
        round_trip::<TraceRow>(&cells)?;
    }

    #[test]
    fn a_side_trace_row_round_trips_in_the_hand_written_format(cells in side_cells()) {
        round_trip::<SideRow>(&cells)?;
    }

    #[test]
    fn an_inbox_row_round_trips_in_the_hand_written_format(cells in inbox_cells()) {
        round_trip::<InboxRow>(&cells)?;
    }

    #[test]
    fn a_sample_comes_back_from_its_inbox_row(cells in inbox_cells(), run_id in any::<u64>()) {
        let row = &InboxRow::read_rows(&format!("{}\n", cells.join(",")), 2).unwrap()[0];
        let one = InboxRow { joint: 0, ..row.clone() };
        let sample = InboxRow::sample(std::slice::from_ref(&one), run_id);
        let again: Vec<InboxRow> = InboxRow::of_sample(row.step, row.recv_ns, &row.kind, &sample, row.verdict, row.clock_err_ns).collect();
        prop_assert_eq!(again.len(), 1);
        prop_assert_eq!(again[0].line(), one.line());
        prop_assert_eq!(sample.run_id, run_id);
    }

    /// What a loop records (times in ns up to 10^6 s) comes back as it was.
    #[test]
    fn telemetry_comes_back_from_its_side_row(
        t_ns in 0i64..1_000_000_000_000_000, values in prop::collection::vec(float(), 8),
        ns in prop::collection::vec(prop::option::of(-1_000_000_000_000i64..1_000_000_000_000_000), 5),
        lateness_ns in any::<i32>(), safe in any::<bool>(), epoch in any::<u32>(),
        device_age_ns in prop::option::of(0i64..1_000_000_000_000), device_fault in any::<bool>(),
        energy in prop::collection::vec(float(), 5),
    ) {
        let t = Telemetry {
            t_ns, x: values[0], v: values[1], force: values[2], u: values[3],
            xmhat: values[4], vmhat: values[5], xshat: values[6], vshat: values[7],
            age_ns: ns[0], used: UsedDelays { m2s_ns: ns[1], s2m_ns: ns[2] }, safe, epoch,
            device_age_ns, device_fault,
            port: Port { v: energy[0], f: energy[1] }, power: energy[2],
            energy: Energy { e_in: energy[3], e_out: energy[4] },
        };
        let row = SideRow::new(&t, ns[3], i64::from(lateness_ns), 0, ns[4], None);
        let back = SideRow::read_rows(&format!("{}\n", row.line()), 2).unwrap()[0];
        let got = back.telemetry();
        prop_assert_eq!((got.t_ns, got.age_ns, got.used, got.safe, got.epoch), (t.t_ns, t.age_ns, t.used, t.safe, t.epoch));
        prop_assert_eq!((got.device_age_ns, got.device_fault), (t.device_age_ns, t.device_fault));
        prop_assert_eq!(SideRow::new(&got, None, 0, 0, None, None).line(), SideRow::new(&t, None, 0, 0, None, None).line());
        prop_assert_eq!(back.node_part().line(), SideRow::new(&t, None, 0, 0, None, None).line());
    }
}

#[test]
fn the_headers_are_the_field_names_in_order() {
    assert_eq!(TraceRow::columns().len(), 43);
    assert_eq!(&TraceRow::columns()[..3], ["scheme", "t_s", "xm"]);
    // The energy columns come after the 32 of the first version.
    assert_eq!(TraceRow::columns()[31], "that_s_s2m_s");
    assert_eq!(&TraceRow::columns()[32..34], ["port_v_m", "port_f_m"]);
    assert_eq!(TraceRow::columns()[42], "e_channel");
    assert_eq!(SideRow::columns().len(), 27);
    assert_eq!(&SideRow::columns()[19..21], ["device_age_s", "device_fault"]);
    assert_eq!(&SideRow::columns()[21..], ["port_v", "port_f", "power", "e_in", "e_out", "joint"]);
    assert_eq!(SideRow::columns()[15], "safe");
    assert_eq!(InboxRow::columns().len(), 23);
    assert_eq!(&InboxRow::columns()[21..], ["clock_err_ns", "joint"]);
    // A written line has one field per column.
    assert_eq!(SideRow::default().line().split(',').count(), SideRow::columns().len());
    assert_eq!(TraceRow::default().line().split(',').count(), TraceRow::columns().len());
}

#[test]
fn a_force_row_is_the_force_and_zeros() {
    let row = InboxRow::of_force(3, 5_000_000, 7, &[-1.5e-9], Verdict::Implausible).next().unwrap();
    assert_eq!(row.line(), "3,5000000,force,7,0,0,0,-0.0000000015,-1,0,0,0,0,0,0,0,0,0,0,0,implausible,0,0");
    assert!(row.is_force());
}

#[test]
fn a_torn_last_line_is_left_out_and_a_header_alone_is_no_rows() {
    let head = SideRow::columns().join(",");
    let full = SideRow::new(&Default::default(), Some(3), 4, 5, None, Some(1)).line();
    let text = format!("{head}\n{full}\n{}", &full[..full.len() - 3]);
    assert_eq!(SideRow::read(&text).unwrap().len(), 1);
    assert_eq!(SideRow::read(&format!("{head}\n")).unwrap(), vec![]);
    assert_eq!(SideRow::read(&format!("{head}\r\n{full}\r\n")).unwrap().len(), 1);
}

#[test]
fn a_side_trace_from_before_external_plants_reads_as_a_simulated_plants() {
    let old_head = SideRow::columns()[..19].join(",");
    let row = SideRow { t_s: 0.5, x: 1.0, safe: true, ..SideRow::default() };
    let line = row.line();
    let old_line = line.rsplitn(9, ',').nth(8).unwrap();
    let back = SideRow::read(&format!("{old_head}\n{old_line}\n")).unwrap();
    assert_eq!(back.len(), 1);
    assert!(back[0].device_age_s.is_nan() && !back[0].device_fault && back[0].e_in.is_nan());
    let unrecorded = SideRow { device_age_s: f64::NAN, port_v: f64::NAN, port_f: f64::NAN, power: f64::NAN, ..row };
    assert_eq!(back[0].line(), SideRow { e_in: f64::NAN, e_out: f64::NAN, ..unrecorded }.line());
}

#[test]
fn a_side_trace_from_before_the_energy_columns_reads_with_them_unrecorded() {
    let old_head = SideRow::columns()[..21].join(",");
    let row = SideRow { t_s: 0.5, x: 1.0, device_age_s: 0.001, device_fault: true, ..SideRow::default() };
    let line = row.line();
    let old_line = line.rsplitn(7, ',').nth(6).unwrap();
    let back = SideRow::read(&format!("{old_head}\n{old_line}\n")).unwrap();
    assert_eq!((back[0].device_age_s, back[0].device_fault), (0.001, true));
    assert!([back[0].port_v, back[0].port_f, back[0].power, back[0].e_in, back[0].e_out].iter().all(|v| v.is_nan()));
    // Any other header is still refused.
    let head = SideRow::columns()[..20].join(",");
    assert!(SideRow::read(&format!("{head}\n")).is_err());
}

#[test]
fn bad_input_is_named_by_line_and_column() {
    let head = SideRow::columns().join(",");
    let good = SideRow::default().line();
    let err = |text: &str| SideRow::read(text).unwrap_err().to_string();
    assert_eq!(err(""), "side trace line 1: no header line");
    assert!(err("t_s,x\n1,2\n").starts_with("side trace line 1: unknown header `t_s,x` (version 4 is `t_s,x,v,"));
    let with = |i: usize, v: &str| {
        let mut cells: Vec<&str> = good.split(',').collect();
        cells[i] = v;
        format!("{head}\n{good}\n{}\n", cells.join(","))
    };
    assert_eq!(err(&with(1, "zero")), "side trace line 3: column `x` is `zero`: invalid float literal");
    assert_eq!(err(&format!("{head}\n{good},1\n")), "side trace line 2: 28 fields, the header has 27");
    assert!(err(&with(15, "2")).ends_with("a flag is 0 or 1, not 2"), "{}", err(&with(15, "2")));
    let inbox =
        InboxRow::of_force(0, 0, 0, &[1.0], Verdict::Accepted).next().unwrap().line().replace("accepted", "maybe");
    let e = InboxRow::read(&format!("{}\n{inbox}\n", InboxRow::columns().join(","))).unwrap_err().to_string();
    assert!(e.starts_with("inbox line 2: ") && e.contains("unknown verdict `maybe` (known: accepted, "), "{e}");
}

#[test]
fn the_writer_writes_the_header_then_the_lines() {
    let rows = [SideRow { x: 0.5, epoch: 2, safe: true, ..Default::default() }, SideRow::default()];
    let mut w = RecordWriter::<_, SideRow>::new(Vec::new()).unwrap();
    for r in &rows {
        w.write(r).unwrap();
    }
    let text = String::from_utf8(w.finish().unwrap()).unwrap();
    assert_eq!(text, format!("{}\n{}\n{}\n", SideRow::columns().join(","), rows[0].line(), rows[1].line()));
    assert_eq!(SideRow::read(&text).unwrap(), rows);
    let empty = RecordWriter::<_, InboxRow>::new(Vec::new()).unwrap().finish().unwrap();
    assert_eq!(String::from_utf8(empty).unwrap(), InboxRow::columns().join(",") + "\n");
}

#[test]
fn json_null_reads_as_nan() {
    #[derive(serde::Deserialize)]
    struct T {
        #[serde(deserialize_with = "null_as_nan")]
        a: f64,
    }
    assert!(serde_json::from_str::<T>(r#"{"a": null}"#).unwrap().a.is_nan());
    assert_eq!(serde_json::from_str::<T>(r#"{"a": 2.5}"#).unwrap().a, 2.5);
    assert!(serde_json::from_str::<T>(r#"{"a": "x"}"#).is_err());
}

/// The book's file formats page lists each header as it is.
#[test]
fn the_book_lists_every_header() {
    let page = include_str!("../../../docs/src/reference/files.md");
    for header in [
        TraceRow::columns(),
        SideRow::columns(),
        InboxRow::columns(),
        CompareRow::columns(),
        CompareJointRow::columns(),
        ReleaseRow::columns(),
        TransparencyRow::columns(),
    ] {
        let header = format!("`{}`", header.join(","));
        assert!(page.contains(&header), "docs/src/reference/files.md lacks {header}");
    }
}

#[test]
fn a_transparency_row_round_trips() {
    use crate::analysis::transparency::ImpedanceEstimate;
    use nalgebra::Complex;
    let estimate = ImpedanceEstimate {
        step_s: 1e-3,
        segment: 4,
        segments: 3,
        freq_hz: vec![250.0, 500.0],
        z: vec![Complex::new(0.0, 10.0), Complex::new(-1.0, -0.0)],
        coherence: vec![0.75, 1.0],
    };
    let rows = TransparencyRow::of("chirp", "nominal", "proposed", ImpedanceKind::Zt, &estimate);
    let mut w = RecordWriter::<_, TransparencyRow>::new(Vec::new()).unwrap();
    for r in &rows {
        w.write(r).unwrap();
    }
    let text = String::from_utf8(w.finish().unwrap()).unwrap();
    let want = "experiment,condition,scheme,which,freq_hz,magnitude_db,phase_deg,coherence\n\
                chirp,nominal,proposed,Zt,250,20,90,0.75\n\
                chirp,nominal,proposed,Zt,500,0,180,1\n";
    assert_eq!(text, want);
    assert_eq!(TransparencyRow::read(&text).unwrap(), rows);
    let ze = TransparencyRow { which: ImpedanceKind::Ze, magnitude_db: f64::NEG_INFINITY, ..rows[0].clone() };
    assert_eq!(ze.line(), "chirp,nominal,proposed,Ze,250,-inf,90,0.75");
    let e = TransparencyRow::read(&text.replace("Zt,500", "Zs,500")).unwrap_err().to_string();
    assert_eq!(e, "transparency line 3: unknown variant `Zs`, expected `Zt` or `Ze`");
}
