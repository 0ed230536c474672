"""One line for a warning said many times: a logging filter that lets a message through once and
counts its repeats (a manifest of many people loading one motion said the same two warnings for
each), and a summary of the counts when the command ends."""
import logging


class RepeatedWarnings(logging.Filter):
    def __init__(self):
        super().__init__()
        self.counts = {}

    def filter(self, record):
        verdict = getattr(record, "_first_saying", None)  # each handler asks: count a record once
        if verdict is None:
            key = (record.levelno, record.getMessage())
            self.counts[key] = self.counts.get(key, 0) + 1
            verdict = record._first_saying = self.counts[key] == 1
        return verdict

    def summary(self):
        """Lines for the messages said more than once: the first words and how often."""
        return [f"{logging.getLevelName(level)} (said {count} times in all) {message[:120]}"
                for (level, message), count in self.counts.items() if count > 1]
