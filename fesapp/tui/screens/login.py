"""Login: user name and password; the store's own message on failure (never which was wrong)."""

from __future__ import annotations

from rich.markup import escape
from textual import work
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.screen import Screen
from textual.widgets import Button, Footer, Input, Static

from fesapp.store import Actor, AuthError
from fesapp.tui import data
from fesapp.tui.widgets.topbar import TopBar


class LoginScreen(Screen[None]):
    def compose(self) -> ComposeResult:
        yield TopBar("Log in")
        with Vertical(id="login-box"):
            if self.app.mock:
                user, password = self.app.demo_credentials or ("", "")
                yield Static(
                    "[b]DEMO[/b]: simulated patient and devices, demo database.\n"
                    f"User [b]{user}[/b]   password [b]{password}[/b]",
                    id="demo-credentials",
                )
            elif not data.has_accounts(self.app.store):
                yield Static(
                    "No accounts exist in this database yet. Create an admin first:\n"
                    "fesapp user add NAME --role admin",
                    id="no-accounts",
                    classes="warning",
                    markup=False,
                )
            yield Static("User name", classes="label")
            yield Input(id="username", placeholder="user name")
            yield Static("Password", classes="label")
            yield Input(id="password", password=True, placeholder="password")
            yield Button("Log in", id="login", variant="primary")
            yield Static("", id="login-message")
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#username", Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "username":
            self.query_one("#password", Input).focus()
        else:
            self.submit()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.submit()

    def submit(self) -> None:
        username = self.query_one("#username", Input).value.strip()
        password = self.query_one("#password", Input).value
        if not username or not password:
            self.show_message("Enter your user name and password.")
            return
        self.query_one("#login", Button).disabled = True
        self.show_message("Checking…")
        self.authenticate(username, password)

    @work(thread=True, exclusive=True, exit_on_error=False, group="login")
    def authenticate(self, username: str, password: str) -> None:
        # Argon2 verification takes a noticeable moment: off the UI thread.
        try:
            actor = self.app.store.authenticate(username, password)
        except AuthError as exc:
            self.app.call_from_thread(self.failed, exc.ui_message)
            return
        except Exception as exc:
            from fesapp.tui.errors import error_message

            message = error_message(
                "The database could not be read", exc, "The database could not be read: {}"
            )
            self.app.call_from_thread(self.failed, escape(message))
            return
        self.app.call_from_thread(self.succeeded, actor)

    def failed(self, message: str) -> None:
        password = self.query_one("#password", Input)
        password.value = ""
        password.focus()
        self.query_one("#login", Button).disabled = False
        self.show_message(message)

    def succeeded(self, actor: Actor) -> None:
        self.app.logged_in(actor)

    def show_message(self, text: str) -> None:
        self.query_one("#login-message", Static).update(text)
