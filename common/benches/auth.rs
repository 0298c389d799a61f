//! Criterion benchmarks of the authentication code per sample (`common::auth`): signing
//! and verifying one sample, against the encoding and decoding of the same sample as the
//! in-run baseline; one joint (135 bytes) and sixteen (1215 bytes).

use common::auth::MacKey;
use common::sample::{JointSample, PerJoint};
use common::wire::{decode, encode, Message};
use common::Sample;
use criterion::{black_box, criterion_group, criterion_main, Criterion};

/// A master sample of `joints` joints, mid-run.
fn message(joints: usize) -> Message {
    let joint = JointSample { x: 0.1, v: 0.2, force: 0.3, words: [0.4; 6] };
    Message::Master(Sample {
        run_id: 0x1234_5678_9abc_def0,
        seq: 9600,
        stamp_ns: 9_600_000_000,
        delay_in_ns: 400_000_000,
        sync: Default::default(),
        joints: PerJoint::from_elem(joint, joints),
    })
}

/// Per sample: encode + decode (the baseline), sign, verify, sign + verify.
fn per_sample(c: &mut Criterion) {
    let key = MacKey::new(&[7u8; 32]);
    let scope = "teleop/run1234x56789/m2s";
    for joints in [1, 16] {
        let m = message(joints);
        let bytes = encode(&m);
        let tag = key.sign(scope, &bytes);
        c.bench_function(&format!("auth/encode_decode_{joints}_joint"), |b| {
            b.iter(|| black_box(decode(&encode(black_box(&m)))))
        });
        c.bench_function(&format!("auth/sign_{joints}_joint"), |b| {
            b.iter(|| black_box(key.sign(black_box(scope), black_box(&bytes))))
        });
        c.bench_function(&format!("auth/verify_{joints}_joint"), |b| {
            b.iter(|| black_box(key.verify(black_box(scope), black_box(&bytes), Some(black_box(&tag)))))
        });
        c.bench_function(&format!("auth/sign_verify_{joints}_joint"), |b| {
            b.iter(|| {
                let t = key.sign(black_box(scope), black_box(&bytes));
                black_box(key.verify(scope, &bytes, Some(&t)))
            })
        });
    }
}

criterion_group!(benches, per_sample);
criterion_main!(benches);
