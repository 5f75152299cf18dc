"""Corrupt bags against `twolink analyze` and `twolink bag recover`: truncated at random
offsets, random bytes, wrong metadata. Each gives either a complete result (exit 0) or
one clear line and exit status 2 - never a traceback, never a partial output folder."""
from pathlib import Path
import shutil

import numpy as np
from test_analysis import write_bag
import yaml

from twolink_cli.main import main


def run(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.err


def complete_chunk_messages(mcap_path):
    """Messages in the complete chunks of an MCAP file, by the independent mcap reader."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    count = 0
    with open(mcap_path, 'rb') as stream:
        try:
            for record in StreamReader(stream, emit_chunks=False).records:
                if isinstance(record, Message):
                    count += 1
        except Exception:              # the truncated tail: everything before is counted
            pass
    return count


def variants(tmp_path, rng):
    good = tmp_path / 'good'
    write_bag(good, n=6000)                        # ~1.8 MB: more than one 1 MiB chunk
    mcap = next(good.glob('*.mcap'))
    data = mcap.read_bytes()
    meta = yaml.safe_load((good / 'metadata.yaml').read_text())
    out = {}

    def make(label, payload, metadata='same'):
        folder = tmp_path / label
        folder.mkdir()
        (folder / mcap.name).write_bytes(payload)
        if metadata == 'same':
            shutil.copy(good / 'metadata.yaml', folder / 'metadata.yaml')
        elif metadata is not None:
            (folder / 'metadata.yaml').write_text(metadata)
        out[label] = folder
    for i, cut in enumerate(sorted(rng.integers(1, len(data), 12))):
        make(f'truncated_{i}_at_{cut}', data[:cut], 'same' if i % 2 else None)
    for i in range(8):
        flipped = bytearray(data)
        for pos in rng.integers(0, len(data), int(rng.integers(1, 64))):
            flipped[pos] ^= int(rng.integers(1, 256))
        make(f'flipped_{i}', bytes(flipped))
    make('random_bytes', rng.bytes(len(data)))
    make('empty_file', b'')
    make('bad_yaml', data, 'rosbag2_bagfile_information: [1, 2')
    for label, change in (('wrong_version', ('version', 99)),
                          ('wrong_storage', ('storage_identifier', 'sqlite3')),
                          ('missing_file', ('relative_file_paths', ['nope.mcap'])),
                          ('no_topics', ('topics_with_message_count', []))):
        bad = yaml.safe_load(yaml.safe_dump(meta))
        bad['rosbag2_bagfile_information'][change[0]] = change[1]
        make(label, data, yaml.safe_dump(bad))
    make('metadata_not_a_mapping', data, '- 1\n- 2\n')
    return out, mcap.name


def check_outcome(label, code, err, out_dir):
    assert code in (0, 2), (label, code, err)
    assert 'Traceback' not in err, (label, err)
    assert not Path(str(out_dir) + '.partial').exists(), label
    if code == 2:
        assert len(err.strip().splitlines()) == 1, (label, err)
        assert not out_dir.exists(), label


def test_corrupt_bags_never_crash_analyze_or_recover(tmp_path, capsys):
    rng = np.random.default_rng(7)
    cases, mcap_name = variants(tmp_path, rng)
    outcomes = {'analyze': {0: 0, 2: 0}, 'recover': {0: 0, 2: 0}}
    for label, folder in cases.items():
        out = tmp_path / f'analysis_{label}'
        code, err = run(capsys, 'analyze', str(folder), '--out', str(out))
        check_outcome(label, code, err, out)
        outcomes['analyze'][code] += 1
        if code == 0:
            assert (out / 'metrics.json').is_file() and (out / 'report.html').is_file()
        rec = tmp_path / f'recovered_{label}'
        code, err = run(capsys, 'bag', 'recover', str(folder), '-o', str(rec))
        check_outcome(label, code, err, rec)
        outcomes['recover'][code] += 1
        if code == 0:
            if label.startswith('truncated'):
                # every message of every chunk that reached the disk, none invented
                from rosbags.highlevel import AnyReader
                with AnyReader([rec]) as reader:
                    got = sum(1 for _ in reader.messages())
                assert got == complete_chunk_messages(folder / mcap_name), label
    print(f'FIGURE corrupt_bag_cases={len(cases)}')
    print(f'FIGURE corrupt_bag_outcomes={outcomes}')
    assert outcomes['analyze'][2] >= 10 and outcomes['recover'][0] >= 1
