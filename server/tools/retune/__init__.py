"""``wpconsole retune``: new gains tried on a recording (replay of the law, report)."""
