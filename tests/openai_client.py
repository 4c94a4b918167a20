"""Drives `vti serve` with the official `openai` Python package, as a user's client would, and
checks each answer against what the OpenAI API documents for it. Run by the integration test
`serve::the_official_openai_client_is_answered_as_the_api_documents` with the project venv's
Python; exits non-zero, saying which case failed, on the first answer that does not fit.

    python tests/openai_client.py --base-url http://127.0.0.1:PORT/v1 --key KEY --model NAME \
        --image keyframe.png
"""

import argparse
import base64
import json
import sys

import openai


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--base-url", required=True)
    ap.add_argument("--key", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--image", required=True, help="a PNG frame to send")
    a = ap.parse_args()

    client = openai.OpenAI(base_url=a.base_url, api_key=a.key, max_retries=0, timeout=120)
    report = {"openai": openai.__version__}

    models = client.models.list()
    ids = [m.id for m in models.data]
    assert a.model in ids, f"models.list: {ids}"
    report["models"] = ids

    with open(a.image, "rb") as f:
        url = "data:image/png;base64," + base64.b64encode(f.read()).decode()
    with_image = [
        {
            "role": "user",
            "content": [
                {"type": "text", "text": "Describe the route."},
                {"type": "image_url", "image_url": {"url": url}},
            ],
        }
    ]
    text_only = [{"role": "user", "content": "Describe the route."}]

    def answer(r, what):
        assert r.object == "chat.completion", f"{what}: object {r.object}"
        assert r.model == a.model, f"{what}: model {r.model}"
        assert r.usage.total_tokens == r.usage.prompt_tokens + r.usage.completion_tokens, what
        for i, c in enumerate(r.choices):
            assert c.index == i, f"{what}: choice {i} has index {c.index}"
            assert c.message.role == "assistant", f"{what}: role {c.message.role}"
            assert isinstance(c.message.content, str) and c.message.content, f"{what}: {c}"
            assert c.finish_reason in ("stop", "length"), f"{what}: {c.finish_reason}"
        return r

    greedy = dict(model=a.model, max_tokens=24, temperature=0)
    r = answer(client.chat.completions.create(messages=text_only, **greedy), "text only")
    report["text_only"] = r.choices[0].message.content
    text_tokens = r.usage.prompt_tokens

    r = answer(client.chat.completions.create(messages=with_image, **greedy), "with an image")
    report["with_image"] = r.choices[0].message.content
    assert r.usage.prompt_tokens > text_tokens, f"an image adds its tokens: {r.usage}"

    sampled = dict(model=a.model, max_tokens=24, temperature=1.0, seed=7)
    r = answer(client.chat.completions.create(messages=with_image, n=3, **sampled), "n=3")
    assert len(r.choices) == 3, f"n=3 gave {len(r.choices)} choices"
    texts = [c.message.content for c in r.choices]
    assert len(set(texts)) > 1, f"n=3 sampled the same text thrice: {texts}"
    again = client.chat.completions.create(messages=with_image, n=3, **sampled)
    assert [c.message.content for c in again.choices] == texts, "the same seed, other texts"
    report["n"] = texts

    pieces, finish, usage, roles = {}, {}, None, set()
    stream = client.chat.completions.create(
        messages=with_image, stream=True, stream_options={"include_usage": True}, **greedy
    )
    for chunk in stream:
        assert chunk.object == "chat.completion.chunk", chunk.object
        if chunk.usage is not None:
            usage = chunk.usage
        for c in chunk.choices:
            if c.delta.role:
                roles.add(c.delta.role)
            pieces[c.index] = pieces.get(c.index, "") + (c.delta.content or "")
            if c.finish_reason:
                finish[c.index] = c.finish_reason
    assert pieces == {0: report["with_image"]}, f"stream: {pieces} vs {report['with_image']!r}"
    assert roles == {"assistant"} and finish.get(0) in ("stop", "length"), (roles, finish)
    assert usage is not None and usage.completion_tokens > 0, f"stream usage: {usage}"
    report["stream"] = pieces[0]

    def refused(kind, status, **kw):
        try:
            client_for = kw.pop("client", client)
            client_for.chat.completions.create(**{**greedy, "messages": text_only, **kw})
        except kind as e:
            assert e.status_code == status, f"{kind.__name__}: status {e.status_code}"
            body = e.body if isinstance(e.body, dict) else {}
            message = body.get("message") or body.get("error", {}).get("message")
            assert message, f"{kind.__name__}: no message in {e.body}"
            return message
        raise AssertionError(f"{kw} was answered; expected {kind.__name__}")

    wrong = openai.OpenAI(base_url=a.base_url, api_key="wrong", max_retries=0)
    report["wrong_key"] = refused(openai.AuthenticationError, 401, client=wrong)
    report["unknown_model"] = refused(openai.NotFoundError, 404, model="no-such-model")
    report["too_many_choices"] = refused(openai.BadRequestError, 400, n=99)
    json.dump(report, sys.stdout)
    print()


if __name__ == "__main__":
    try:
        main()
    except AssertionError as e:
        print(f"openai_client: {e}", file=sys.stderr)
        sys.exit(1)
