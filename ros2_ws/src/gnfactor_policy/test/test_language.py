import json
import logging

import pytest
import torch

from gnfactor_policy.config import LanguageConfig
from gnfactor_policy.language import (
    CachedEncoder,
    HashEncoder,
    build_language_encoder,
    load_clip_text_encoder,
)


def test_hash_encoder_is_deterministic_and_cached():
    a = HashEncoder(77, 32).encode(['pick the red block'])
    b = HashEncoder(77, 32).encode(['pick the red block'])
    assert a.shape == (1, 77, 32) and torch.equal(a, b)
    assert torch.count_nonzero(a[0, 4:]) == 0

    class Counting(HashEncoder):
        calls = 0

        def encode(self, texts):
            Counting.calls += len(texts)
            return super().encode(texts)

    enc = CachedEncoder(Counting(77, 32))
    enc.encode(['a b', 'c', 'a b'])
    enc.encode(['c', 'a b'])
    assert Counting.calls == 2 and len(enc) == 2


def test_bounded_cache_keeps_the_most_recently_used_instructions():
    enc = CachedEncoder(HashEncoder(77, 32), max_entries=3)
    reference = HashEncoder(77, 32)
    for i in range(1000):
        enc.encode([f'push button {i}'])
        assert len(enc) <= 3
    assert len(enc) == 3 and enc.nbytes == 3 * 77 * 32 * 4
    assert [t in enc for t in ('push button 997', 'push button 998', 'push button 999')] == [
        True
    ] * 3
    enc.encode(['push button 997'])  # used again: the newest now
    enc.encode(['open the drawer'])  # evicts the least recently used, 998
    assert 'push button 997' in enc and 'push button 998' not in enc and 'open the drawer' in enc
    # A batch with more distinct texts than the bound is still answered whole and right.
    texts = [f't{i}' for i in range(5)] + ['t0']
    assert torch.equal(enc.encode(texts), reference.encode(texts)) and len(enc) == 3
    with pytest.raises(ValueError, match='cache size must be >= 1'):
        CachedEncoder(HashEncoder(77, 32), max_entries=0)
    unbounded = build_language_encoder(LanguageConfig(encoder='hash', width=32))
    unbounded.encode([f'x{i}' for i in range(100)])
    assert len(unbounded) == 100  # training keeps every instruction


def _tiny_clip_tokenizer(d):
    from transformers import CLIPTokenizer

    vocab = [
        'l',
        'o',
        'w',
        'e',
        'r',
        's',
        't',
        'i',
        'd',
        'n',
        'lo',
        'l</w>',
        'w</w>',
        'r</w>',
        't</w>',
        'low</w>',
        'er</w>',
        'lowest</w>',
        'newer</w>',
        'wider',
        '<unk>',
        '<|startoftext|>',
        '<|endoftext|>',
    ]
    (d / 'vocab.json').write_text(json.dumps({t: i for i, t in enumerate(vocab)}))
    (d / 'merges.txt').write_text('#version: 0.2\nl o\nlo w</w>\ne r</w>\n')
    tok = CLIPTokenizer(str(d / 'vocab.json'), str(d / 'merges.txt'))
    tok.save_pretrained(str(d))


def test_clip_loader_on_a_random_model_of_the_same_architecture(tmp_path):
    from transformers import CLIPTextConfig, CLIPTextModel

    torch.manual_seed(0)
    cfg = CLIPTextConfig(
        hidden_size=512,
        intermediate_size=2048,
        num_hidden_layers=2,
        num_attention_heads=8,
        max_position_embeddings=77,
    )  # the RN50 / ViT-B text tower, 2 of its 12 layers
    ref = CLIPTextModel(cfg).eval()
    ref.save_pretrained(str(tmp_path), safe_serialization=True)
    _tiny_clip_tokenizer(tmp_path)
    enc = load_clip_text_encoder(str(tmp_path))
    feats = enc.encode(['lower newer', 'low'])
    assert feats.shape == (2, 77, 512)
    batch = enc.tokenizer(['lower newer'], padding='max_length', max_length=77, return_tensors='pt')
    with torch.no_grad():
        want = ref(**batch).last_hidden_state
    assert torch.allclose(feats[:1], want, atol=1e-5)
    wrapped = build_language_encoder(
        LanguageConfig(encoder='clip', path=str(tmp_path), tokens=77, width=512)
    )
    assert torch.allclose(wrapped.encode(['low']), feats[1:], atol=1e-6)
    with pytest.raises(ValueError, match='language.width'):
        build_language_encoder(
            LanguageConfig(encoder='clip', path=str(tmp_path), tokens=77, width=384)
        )


def test_clip_loader_names_a_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match='CLIP directory'):
        load_clip_text_encoder(str(tmp_path / 'nope'))
    with pytest.raises(FileNotFoundError, match='no weights'):
        load_clip_text_encoder(str(tmp_path))


def test_embedded_minilm_works_offline(caplog):
    caplog.set_level(logging.INFO)
    enc = build_language_encoder(LanguageConfig(encoder='minilm', tokens=77, width=384))
    f = enc.encode(['pick up the red block', 'open the top drawer'])
    assert f.shape == (2, 77, 384)
    assert torch.count_nonzero(f[0, 20:]) == 0  # padding tokens are zeroed
    assert not torch.allclose(f[0, 1], f[1, 1])
    assert 'minilm' in caplog.text
