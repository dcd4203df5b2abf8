//! `#[imost_core::plugin(kind, summary)]`: registers a plugin's config type under one
//! kind string, both with serde (typetag, so `kind = "…"` in a TOML file deserialises to
//! it) and with the registry `imost list` reads (inventory). The plugin's family comes
//! from the trait it implements (`MemoryConfig` → `Memory`), so neither the kind nor the
//! family can be written twice and drift apart.

use proc_macro::TokenStream;
use quote::quote;
use syn::parse::{Parse, ParseStream};
use syn::{ItemImpl, LitStr, Token, parse_macro_input};

/// The attribute's arguments: the kind, then a one-line summary.
struct Arguments {
    kind: LitStr,
    summary: LitStr,
}

impl Parse for Arguments {
    fn parse(input: ParseStream<'_>) -> syn::Result<Self> {
        let kind: LitStr = input.parse()?;
        input.parse::<Token![,]>()?;
        let summary: LitStr = input.parse()?;
        input.parse::<Option<Token![,]>>()?;
        if kind.value().is_empty()
            || !kind.value().chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        {
            return Err(syn::Error::new(kind.span(), "a plugin kind is snake_case: lowercase letters, digits and `_`"));
        }
        Ok(Self { kind, summary })
    }
}

/// Registers the config type of an `impl <Family>Config for <Type>` block as the plugin
/// `kind` of that family; see the crate's documentation.
#[proc_macro_attribute]
pub fn plugin(arguments: TokenStream, item: TokenStream) -> TokenStream {
    let Arguments { kind, summary } = parse_macro_input!(arguments as Arguments);
    let block = parse_macro_input!(item as ItemImpl);
    let Some((config_trait, _)) = &block.trait_ else {
        return syn::Error::new_spanned(&block.self_ty, "#[plugin] goes on an `impl <Family>Config for <Type>` block")
            .to_compile_error()
            .into();
    };
    let Some(family) = config_trait
        .segments
        .last()
        .and_then(|segment| segment.ident.to_string().strip_suffix("Config").map(str::to_owned))
        .filter(|family| !family.is_empty())
    else {
        return syn::Error::new_spanned(
            config_trait,
            "#[plugin]'s trait is a family's config trait, such as `MemoryConfig`",
        )
        .to_compile_error()
        .into();
    };
    let family = syn::Ident::new(&family, proc_macro2::Span::call_site());
    quote! {
        #[::typetag::serde(name = #kind)]
        #block

        ::imost_core::__private::inventory::submit! {
            ::imost_core::config::PluginInfo {
                family: ::imost_core::config::Family::#family,
                kind: #kind,
                summary: #summary,
            }
        }
    }
    .into()
}
